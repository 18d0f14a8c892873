"""Stage I: a learned point correspondence between a human template and a robot surface.

Pipeline on plain arrays (the caller supplies meshes in the world frame of :mod:`umr_pin.conventions`)::

    sample_even (both surfaces)  ->  CanonicalFrame (centre at the pelvis, divide by height)
    geodesic_knn (human samples) ->  train_correspondence  ->  bind_to_mesh (robot: link; human: triangle)
    cache_key / save_correspondence / load_correspondence;  quality measures.

:func:`build_correspondence` (robot, source template) runs the whole stage with the cache and returns
the :class:`Correspondence` that Stage II reads; :func:`build_from_arrays` is its inner step on arrays.
"""

from .binding import (
    MeshBinding,
    bind_to_mesh,
    interpolate,
    point_labels,
    vertex_normals,
)
from .build import (
    build_correspondence,
    build_from_arrays,
    cache_path,
    main_faces,
    quality_report,
)
from .cache import FORMAT_VERSION, cache_key, load_correspondence, save_correspondence
from .canonical import (
    CanonicalFrame,
    body_height,
    pelvis_center_from_segments,
    template_order,
)
from .correspondence import Correspondence
from .geodesic import edge_pairs, geodesic_knn, sample_graph
from .quality import (
    coverage,
    normalized_chamfer,
    segment_link_share,
    segment_link_table,
    semantic_joint_sets,
    uncovered_links,
)
from umr_pin.sampling import (
    SurfaceSamples,
    face_areas,
    farthest_point_sampling,
    sample_even,
    sample_surface,
)
from .train import TrainSettings, augment, train_correspondence

#: Names of the torch modules, imported on first access (PEP 562): a run that loads a cached
#: correspondence never imports torch.
_LAZY = {"EdgeSmoothness": "losses", "chamfer_loss": "losses", "edge_smoothness_loss": "losses",
         "repulsion_loss": "losses", "PointNetEncoder": "network", "TemplateResidualAE": "network"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "FORMAT_VERSION",
    "CanonicalFrame",
    "Correspondence",
    "EdgeSmoothness",
    "MeshBinding",
    "PointNetEncoder",
    "SurfaceSamples",
    "TemplateResidualAE",
    "TrainSettings",
    "augment",
    "bind_to_mesh",
    "body_height",
    "build_correspondence",
    "build_from_arrays",
    "cache_key",
    "cache_path",
    "chamfer_loss",
    "coverage",
    "edge_pairs",
    "edge_smoothness_loss",
    "face_areas",
    "farthest_point_sampling",
    "geodesic_knn",
    "interpolate",
    "load_correspondence",
    "main_faces",
    "normalized_chamfer",
    "pelvis_center_from_segments",
    "point_labels",
    "quality_report",
    "repulsion_loss",
    "sample_even",
    "sample_graph",
    "sample_surface",
    "save_correspondence",
    "segment_link_share",
    "segment_link_table",
    "semantic_joint_sets",
    "template_order",
    "train_correspondence",
    "uncovered_links",
    "vertex_normals",
]
