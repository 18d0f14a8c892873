"""Environment of a motion: static scene meshes and moving objects (input, convex parts, samples).

:mod:`.objects` (the ``Scene`` and ``SceneObject`` dataclasses, human-to-robot scaling), :mod:`.io`
(OBJ/STL/PLY meshes, CSV/npz poses), :mod:`.decompose` (convex parts: CoACD, V-HACD or the hull),
:mod:`.sampling` (area-weighted surface samples per object) and :mod:`.geometry` (coal hulls placed
per frame).  Conventions: world frame z up, metres, quaternions x, y, z, w.
"""

from umr_pin.scene.decompose import available_method, convex_parts, with_convex_parts
from umr_pin.scene.geometry import PlacedParts, SceneGeometry
from umr_pin.scene.io import load_mesh, load_poses, load_scene
from umr_pin.scene.objects import Scene, SceneObject, box_mesh, identity_poses
from umr_pin.scene.sampling import EnvironmentPoints, sample_scene

__all__ = ["EnvironmentPoints", "PlacedParts", "Scene", "SceneGeometry", "SceneObject", "available_method",
           "box_mesh", "convex_parts", "identity_poses", "load_mesh", "load_poses", "load_scene", "sample_scene",
           "with_convex_parts"]
