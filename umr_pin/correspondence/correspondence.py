"""The Stage I result that Stage II reads: N ordered pairs (human point i <-> robot point i) with bindings.

Human side (the source template, T-pose, metres, world frame of :mod:`umr_pin.conventions`): point i
lies on template triangle ``human_faces[i]`` with barycentric weights ``human_bary[i]``, so at frame t::

    s_i(t) = sum_k human_bary[i, k] * V_t[faces[human_faces[i], k]]

Robot side: point i is fixed in the frame of Pinocchio joint ``robot_joint_ids[i]`` (its link is
``robot_links[i]``, the first BODY frame of that joint), so at configuration q::

    p_i(q) = R_j(q) robot_local_points[i] + o_j(q),      n_i(q) = R_j(q) robot_local_normals[i]

and ``robot_points`` / ``robot_normals`` are these at ``robot_tpose``. ``segments[i]`` labels both
points of pair i (the robot point inherits the human point's label); all -1 for an unsegmented source.
``scale = robot_height / human_height`` is the reference's uniform human-to-robot scale.

Storage: one ``.npz`` (atomic, no pickles) holding every field, ``robot_links`` as a unicode array,
``quality`` as a JSON string, plus the cache key and :data:`~.cache.FORMAT_VERSION`
(:func:`~.cache.save_correspondence`). :meth:`Correspondence.load` refuses a file of another format
version or, when ``expected_key`` is given, of another key.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError

from .cache import FORMAT_FIELD, FORMAT_VERSION, KEY_FIELD, save_correspondence

#: Stored name of the JSON-encoded quality dict.
QUALITY_FIELD = "quality_json"
_ARRAYS = {  # name -> (dtype kind, trailing shape)
    "human_faces": ("i", ()), "human_bary": ("f", (3,)), "human_points": ("f", (3,)), "segments": ("i", ()),
    "robot_joint_ids": ("i", ()), "robot_links": ("U", ()), "robot_local_points": ("f", (3,)),
    "robot_local_normals": ("f", (3,)), "robot_points": ("f", (3,)), "robot_normals": ("f", (3,)),
}
_FLOATS = ("human_height", "robot_height", "scale")
_STRINGS = ("template_hash", "robot_hash")


@dataclass(frozen=True)
class Correspondence:
    """N ordered human/robot point pairs and their bindings (see the module docstring).

    Attributes:
        key: the cache key of the inputs that produced it.
        n_points: N.
        human_faces: (N,) int64 template triangle of each human point.
        human_bary: (N, 3) float64 barycentric weights on that triangle (rows sum to 1).
        human_points: (N, 3) float64 metres, template (T-pose) world positions.
        segments: (N,) int64 labels into :data:`umr_pin.sources.segments.SEGMENTS`, all -1 when unsegmented.
        robot_joint_ids: (N,) int64 Pinocchio joint ids.
        robot_links: (N,) str link (BODY frame) names of those joints.
        robot_local_points: (N, 3) float64 metres in the joint frame.
        robot_local_normals: (N, 3) float64 unit outward normals in the joint frame.
        robot_points, robot_normals: (N, 3) float64 world positions (m) and unit normals at ``robot_tpose``.
        robot_tpose: (nq,) float64 the robot configuration of the binding.
        human_height, robot_height: metres, the normalisation heights (z extents at the T-poses).
        scale: ``robot_height / human_height``.
        template_hash, robot_hash: content hashes of the source template and of the robot description.
        quality: the quality report (:func:`umr_pin.correspondence.build.quality_report`).
    """

    key: str
    n_points: int
    human_faces: np.ndarray
    human_bary: np.ndarray
    human_points: np.ndarray
    segments: np.ndarray
    robot_joint_ids: np.ndarray
    robot_links: np.ndarray
    robot_local_points: np.ndarray
    robot_local_normals: np.ndarray
    robot_points: np.ndarray
    robot_normals: np.ndarray
    robot_tpose: np.ndarray
    human_height: float
    robot_height: float
    scale: float
    template_hash: str
    robot_hash: str
    quality: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = int(self.n_points)
        object.__setattr__(self, "n_points", n)
        for name, (kind, tail) in _ARRAYS.items():
            value = np.asarray(getattr(self, name))
            if kind == "i":
                value = value.astype(np.int64)
            elif kind == "f":
                value = value.astype(np.float64)
            else:
                value = value.astype(str)
            if value.shape != (n, *tail):
                raise InputError(f"Correspondence.{name} must have shape {(n, *tail)}, got {value.shape}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        tpose = np.asarray(self.robot_tpose, dtype=np.float64).reshape(-1)
        tpose.setflags(write=False)
        object.__setattr__(self, "robot_tpose", tpose)
        for name in _FLOATS:
            object.__setattr__(self, name, float(getattr(self, name)))
        if not (self.human_height > 0 and self.robot_height > 0):
            raise InputError(f"Correspondence heights must be positive, got {self.human_height}, {self.robot_height}")

    # ---------------------------------------------------------------------------------- robot check
    def check_robot(self, robot) -> None:
        """Raise :class:`InputError` unless ``robot`` (a RobotModel) has these joints, links and nq.

        Every ``robot_joint_ids[i]`` must be a joint of the loaded model whose first BODY frame is
        ``robot_links[i]``, and ``robot_tpose`` must have the model's nq.
        """
        model = robot.model
        rid = getattr(robot, "id", "robot")
        if len(self.robot_tpose) != model.nq:
            raise InputError(f"correspondence {self.key[:12]}... was built for a robot with nq = {len(self.robot_tpose)}, "
                             f"but '{rid}' has nq = {model.nq}; rebuild it with `umr-pin correspondence --robot {rid}`")
        body = link_names(model)
        for jid, link in sorted(set(zip(self.robot_joint_ids.tolist(), self.robot_links.tolist()))):
            if not 0 < jid < model.njoints or body.get(jid) != link:
                raise InputError(f"correspondence {self.key[:12]}... binds points to link '{link}' on joint {jid}, "
                                 f"which robot '{rid}' does not have; rebuild it with "
                                 f"`umr-pin correspondence --robot {rid}`")

    # ------------------------------------------------------------------------------------------ io
    def arrays(self) -> dict[str, np.ndarray]:
        """Every field except ``key`` as npz-ready arrays (``quality`` as a JSON string)."""
        out: dict[str, np.ndarray] = {}
        for f in dataclasses.fields(self):
            if f.name == "key":
                continue
            if f.name == "quality":
                out[QUALITY_FIELD] = np.asarray(json.dumps(self.quality, sort_keys=True, default=_json_default))
            else:
                out[f.name] = np.asarray(getattr(self, f.name))
        return out

    def save(self, path: str | os.PathLike) -> None:
        """Write the correspondence to ``path`` (.npz) atomically, with its key and format version."""
        save_correspondence(path, self.arrays(), self.key)

    @classmethod
    def load(cls, path: str | os.PathLike, expected_key: str | None = None) -> Correspondence:
        """Read a file written by :meth:`save`.

        Raises:
            InputError: the file is missing or unreadable, has another format version, lacks a field,
                or (with ``expected_key``) was built from other inputs.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                data = {k: npz[k] for k in npz.files}
        except (OSError, ValueError, EOFError) as exc:
            raise InputError(f"correspondence file {path} cannot be read ({exc}); rebuild it") from None
        version = int(data.pop(FORMAT_FIELD, -1))
        if version != FORMAT_VERSION:
            raise InputError(f"correspondence file {path} has format version {version}, expected {FORMAT_VERSION}; "
                             "rebuild it with `umr-pin correspondence --force`")
        if KEY_FIELD not in data:
            raise InputError(f"correspondence file {path} has no cache key; rebuild it")
        key = str(data.pop(KEY_FIELD))
        if expected_key is not None and key != expected_key:
            raise InputError(f"correspondence file {path} was built from other inputs (key {key[:12]}..., "
                             f"expected {expected_key[:12]}...); rebuild it")
        names = [f.name for f in dataclasses.fields(cls) if f.name not in ("key", "quality")]
        missing = [n for n in names + [QUALITY_FIELD] if n not in data]
        if missing:
            raise InputError(f"correspondence file {path} lacks {missing}; rebuild it")
        values = {n: data[n] for n in names}
        for name in _STRINGS:
            values[name] = str(values[name])
        values["n_points"] = int(values["n_points"])
        return cls(key=key, quality=json.loads(str(data[QUALITY_FIELD])), **values)


def link_names(model: pin.Model) -> dict[int, str]:
    """Joint id -> its link name: the first BODY frame attached to that joint (else the joint's name)."""
    names: dict[int, str] = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint > 0 and f.parentJoint not in names:
            names[int(f.parentJoint)] = f.name
    for jid in range(1, model.njoints):
        names.setdefault(jid, model.names[jid])
    return names


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot store a {type(value).__name__} in the quality report")
