"""``RobotModel``: a Pinocchio model of a humanoid with a free-flyer root.

Loads a URDF (``pin.buildModelsFromUrdf``) or an MJCF (``pin.buildModelFromMJCF``) with a free-flyer
root, its collision and visual geometry, joint limits intersected with the registry's overrides, and
the frames the rest of umr-pin needs.  Configurations follow :mod:`umr_pin.conventions`.

The description's own root frame may be y-up or face another axis (``RobotSpec.up`` / ``forward``);
the neutral and T-pose configurations put the robot in the world convention (z up, facing +x) by
the root orientation, so nothing downstream needs to know.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import re
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from umr_pin.conventions import ROOT_NQ, matrix_to_quat_xyzw
from umr_pin.errors import ConfigError, InputError
from umr_pin.robot.registry import RobotSpec, resolve

log = logging.getLogger(__name__)

_AXIS_VEC = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


def axis_vector(axis: str) -> np.ndarray:
    """``"x"``, ``"-y"`` ... -> unit 3-vector."""
    sign = -1.0 if axis.startswith("-") else 1.0
    return sign * np.asarray(_AXIS_VEC[axis.strip("-")], dtype=float)


def base_rotation(up: str, forward: str) -> np.ndarray:
    """Rotation R (3, 3) of the description root frame in the world, such that R @ up = +z, R @ forward = +x."""
    u, f = axis_vector(up), axis_vector(forward)
    left = np.cross(u, f)
    M = np.stack([f, left, u], axis=1)  # model-frame vectors that must become ex, ey, ez
    return M.T


def _mjcf_has_free_joint(path: Path) -> bool:
    text = path.read_text(errors="replace")
    return bool(re.search(r"<freejoint\b", text) or re.search(r"<joint\b[^>]*type\s*=\s*[\"']free[\"']", text))


def _build(spec: RobotSpec) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    path = spec.description
    dirs = [str(d) for d in spec.package_dirs]
    if spec.format == "urdf":
        try:
            # one mesh loader for both geometry models: a mesh that is both the collision and the
            # visual geometry of a link (the G1's, Talos') is read once (G1 1.78 -> 1.13 s); the
            # two models then share that BVH object, which nothing here modifies
            model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
            loader = coal.CachedMeshLoader()
            collision = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.COLLISION, None, dirs, loader)
            visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL, None, dirs, loader)
        except ValueError as e:
            msg = str(e).split("Error:")[0].strip()
            m = re.search(r"Mesh (.+?) could not be found", msg)
            if m:
                raise InputError(f"{path}: mesh file '{m.group(1)}' could not be found "
                                 f"(searched package_dirs {dirs})") from None
            raise InputError(f"{path}: not a valid URDF ({msg})") from None
        return model, collision, visual
    # MJCF
    try:
        if _mjcf_has_free_joint(path):
            model = pin.buildModelFromMJCF(str(path))
        else:
            model = pin.buildModelFromMJCF(str(path), pin.JointModelFreeFlyer())
        collision = pin.buildGeomFromMJCF(model, str(path), pin.GeometryType.COLLISION)
        visual = pin.buildGeomFromMJCF(model, str(path), pin.GeometryType.VISUAL)
    except (ValueError, RuntimeError) as e:
        raise InputError(f"{path}: not a valid MJCF ({str(e).strip()})") from None
    return model, collision, visual


class RobotModel:
    """A humanoid with a free-flyer root.

    Attributes:
        spec: where it came from (registry entry or path).
        model, data: Pinocchio model and a data object for it.
        collision_model, visual_model: Pinocchio geometry models (may be empty).
        joint_names: (n,) names of the scalar joints, in ``q[7:]`` order.
        lower, upper: (n,) position limits (rad or m), the model's intersected with the overrides.
        base_rotation: (3, 3) rotation of the description root frame that makes it z-up, facing +x.
    """

    def __init__(self, spec: RobotSpec):
        self.spec = spec
        self.model, self.collision_model, self.visual_model = _build(spec)
        self.data = self.model.createData()
        m = self.model
        if m.joints[1].shortname() != "JointModelFreeFlyer":
            raise InputError(f"{spec.description}: the root joint is {m.joints[1].shortname()}, expected a free flyer")
        names, idx_q, idx_v = [], [], []
        for jid in range(2, m.njoints):
            j = m.joints[jid]
            if j.nq != 1 or j.nv != 1:
                raise InputError(f"{spec.description}: joint '{m.names[jid]}' has nq={j.nq}, nv={j.nv}; "
                                 "only 1-dof (revolute, prismatic) joints are supported")
            names.append(m.names[jid])
            idx_q.append(j.idx_q)
            idx_v.append(j.idx_v)
        if idx_q != list(range(ROOT_NQ, m.nq)):
            raise InputError(f"{spec.description}: unexpected joint layout in q")
        self.joint_names: tuple[str, ...] = tuple(names)
        self.joint_ids: np.ndarray = np.arange(2, m.njoints)
        self.base_rotation = base_rotation(spec.up, spec.forward)
        self.lower, self.upper = self._limits()

    @classmethod
    def load(cls, robot: str | Path | RobotSpec) -> "RobotModel":
        """A registry id, a registry TOML, a URDF/MJCF path, or a :class:`RobotSpec` -> model."""
        return cls(robot if isinstance(robot, RobotSpec) else resolve(robot))

    # ----------------------------------------------------------------------------------------- sizes
    @property
    def id(self) -> str:
        return self.spec.id

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def mass(self) -> float:
        """Total mass (kg)."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    @property
    def link_names(self) -> tuple[str, ...]:
        """Names of the BODY frames (the URDF links), in frame order."""
        return tuple(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)

    def joint_index(self, name: str) -> int:
        """Index of a scalar joint in ``joint_names`` (ConfigError naming the joint when absent)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ConfigError(f"{self.spec.config_path or self.spec.description}: joint '{name}' is not in the model "
                              f"(it has {self.n_joints} joints, e.g. {', '.join(self.joint_names[:4])} ...)") from None

    def frame_id(self, name: str) -> int:
        """Id of a Pinocchio frame by name (ConfigError when absent)."""
        if not self.model.existFrame(name):
            raise ConfigError(f"{self.spec.description}: no link or frame named '{name}'")
        return self.model.getFrameId(name)

    # ---------------------------------------------------------------------------------------- limits
    def _limits(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array(self.model.lowerPositionLimit[ROOT_NQ:], dtype=float)
        hi = np.array(self.model.upperPositionLimit[ROOT_NQ:], dtype=float)
        # URDF joints without limits (continuous-like revolute) come as +-max float: keep them infinite.
        lo[lo < -1e10] = -np.inf
        hi[hi > 1e10] = np.inf
        bad = lo > hi
        if bad.any():
            raise InputError(f"{self.spec.description}: joints {[self.joint_names[i] for i in np.flatnonzero(bad)]} "
                             "have lower limit above upper limit")
        for name, (olo, ohi) in self.spec.joint_limits.items():
            i = self.joint_index(name)
            nlo, nhi = max(lo[i], olo), min(hi[i], ohi)
            if nlo > nhi:
                raise ConfigError(f"{self.spec.config_path}: joint_limits.{name} = [{olo}, {ohi}] does not overlap "
                                  f"the model range [{lo[i]}, {hi[i]}]")
            lo[i], hi[i] = nlo, nhi
        return lo, hi

    def clip_joints(self, q: np.ndarray) -> np.ndarray:
        """Copy of ``q`` (..., nq) with the joints clamped to the limits."""
        out = np.array(q, dtype=float, copy=True)
        out[..., ROOT_NQ:] = np.clip(out[..., ROOT_NQ:], self.lower, self.upper)
        return out

    # -------------------------------------------------------------------------------- configurations
    def neutral(self) -> np.ndarray:
        """(nq,) root at the origin, upright and facing +x, joints at 0 clamped into their limits."""
        q = np.zeros(self.nq)
        q[3:7] = matrix_to_quat_xyzw(self.base_rotation)
        return self.clip_joints(q)

    def configuration(self, joints: dict[str, float], base: np.ndarray | None = None) -> np.ndarray:
        """``base`` (default :meth:`neutral`) with the named joints set; unknown names are ConfigErrors."""
        q = self.neutral() if base is None else np.array(base, dtype=float, copy=True)
        for name, value in joints.items():
            q[ROOT_NQ + self.joint_index(name)] = float(value)
        return q

    @functools.cached_property
    def tpose(self) -> np.ndarray:
        """(nq,) the T-pose: standing on z = 0, facing +x (see :mod:`umr_pin.robot.tpose`)."""
        from umr_pin.robot.tpose import tpose_configuration

        return tpose_configuration(self)

    def set_root_on_floor(self, q: np.ndarray, floor_z: float = 0.0) -> np.ndarray:
        """Copy of ``q`` shifted vertically so the lowest point of the robot's geometry is at ``floor_z``."""
        out = np.array(q, dtype=float, copy=True)
        out[2] += floor_z - float(self.geometry_vertices(out)[:, 2].min())
        return out

    @functools.cached_property
    def height(self) -> float:
        """Robot height (m) in its T-pose: the z extent of its geometry."""
        z = self.geometry_vertices(self.tpose)[:, 2]
        return float(z.max() - z.min())

    # ------------------------------------------------------------------------------------ kinematics
    def forward(self, q: np.ndarray, data: pin.Data | None = None) -> pin.Data:
        """Forward kinematics and frame placements at ``q``; returns the data object used."""
        data = self.data if data is None else data
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        return data

    def link_placements(self, q: np.ndarray) -> dict[str, pin.SE3]:
        """World placement of every link (BODY frame) at ``q``."""
        data = self.forward(q)
        return {f.name: data.oMf[i].copy() for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY}

    def point_jacobians(self, q: np.ndarray, joint_ids: np.ndarray, local_points: np.ndarray,
                        data: pin.Data | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World positions and Jacobians of points fixed in joint frames.

        For a point with position ``l`` in the frame of joint ``j``, ``p = oMi[j] * l`` and
        ``dp = J dq`` with ``J = J_lin - [p - o_j]x J_ang``, where ``(J_lin, J_ang)`` is the joint's
        LOCAL_WORLD_ALIGNED Jacobian (one per distinct joint), ``dq`` in the tangent space
        ``[v_local, w_local, joints]``.

        Args:
            q: (nq,) configuration.
            joint_ids: (N,) Pinocchio joint ids.
            local_points: (N, 3) metres, in the joint frames.

        Returns:
            ``(p (N, 3) world metres, J (N, 3, nv))``.
        """
        from umr_pin.robot.kinematics import points_and_jacobians

        data = self.data if data is None else data
        pin.computeJointJacobians(self.model, data, np.asarray(q, dtype=float))
        return points_and_jacobians(self.model, data, joint_ids, local_points)

    # -------------------------------------------------------------------------------------- geometry
    @functools.cached_property
    def link_geometry(self):
        """The geometry that represents each link (visual, else collision, else skeleton capsules).

        See :func:`umr_pin.robot.surface.link_geometry`; the surface, the collision set and
        :meth:`geometry_vertices` all use this one choice.
        """
        from umr_pin.robot.surface import link_geometry

        return link_geometry(self)

    @functools.cached_property
    def hull_points(self):
        """Hull vertices of each link's geometry in its joint's frame
        (:class:`umr_pin.evaluate.geometry.HullPoints`, computed once: the floor corners of the
        retargeter and the evaluator's floor and foot metrics read them)."""
        from umr_pin.evaluate.geometry import compute_hull_points

        return compute_hull_points(self)

    @functools.cached_property
    def _geometry_meshes(self) -> list[tuple[int, np.ndarray]]:
        """[(parent joint id, vertices (n, 3) in the joint frame)] of every link's chosen geometry."""
        return [(jid, np.asarray(part.mesh.vertices))
                for jid, parts in self.link_geometry.parts().items() for part in parts]

    def geometry_vertices(self, q: np.ndarray) -> np.ndarray:
        """(V, 3) world vertices of every link's geometry (:attr:`link_geometry`) at ``q``."""
        data = self.forward(q)
        if not self._geometry_meshes:
            return np.array([data.oMi[j].translation for j in range(1, self.model.njoints)])
        parts = []
        for jid, verts in self._geometry_meshes:
            M = data.oMi[jid]
            parts.append(verts @ M.rotation.T + M.translation)
        return np.concatenate(parts, axis=0)

    @functools.cached_property
    def description_hash(self) -> str:
        """sha256 (hex) of the description file and every mesh file it uses (machine-independent)."""
        from umr_pin.robot.meshes import file_bytes_hash

        h = hashlib.sha256()
        h.update(self.spec.description.read_bytes())
        paths = [g.meshPath for gm in (self.visual_model, self.collision_model)
                 for g in gm.geometryObjects if g.meshPath and Path(g.meshPath).is_file()]
        file_bytes_hash(paths, h)
        return h.hexdigest()

    def __repr__(self) -> str:
        return f"RobotModel({self.id!r}, nq={self.nq}, joints={self.n_joints})"
