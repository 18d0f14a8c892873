"""Feet: which links they are, their lowest points over time, ground contacts and foot sliding.

Foot links come from the kinematic tree: among the *leaf* joints (joints without child joints) that
carry geometry, the one whose geometry reaches lowest in the neutral configuration (z up, facing +x)
on the left (mean y > 0) and on the right (mean y < 0).

Per foot and frame t, with the foot's hull vertices ``p_i(t)`` (:mod:`.geometry`) and
``i*(t) = argmin_i z_i(t)``:

* height ``h_t = z_{i*}(t) - z_floor``;
* velocity of that *material* point, central differences ``u_t = (p_{i*}(t+1) - p_{i*}(t-1)) fps / 2``
  (one-sided at the clip ends).  Following the body-fixed point instead of the lowest vertex
  itself keeps a foot that rolls heel to toe at zero slide;
* contact when that material point is below ``contact_height`` at t-1, t and t+1 (the frames its
  velocity is differenced over) and ``|u_t,z| < contact_vz`` (height and vertical speed; the
  horizontal speed is what is measured, so it is not used to detect contact).  Testing the height
  at t alone counted the lift-off and touch-down frames of a swing, whose central difference
  straddles the swing: on the built-in demo the source's own feet, locked in stance (< 1 mm
  slide), measured 0.16 m/s mean slide (p95 1.4 m/s) that way;
* slide speed ``|u_t,xy|`` (m/s) over the contact frames: mean, p95, max.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError
from umr_pin.evaluate.geometry import HullPoints


@dataclass(frozen=True)
class Feet:
    """The two foot links.

    Attributes:
        joints: (left, right) Pinocchio joint ids of the foot links.
        links: (left, right) link names.
    """

    joints: tuple[int, int]
    links: tuple[str, str]


def leaf_joints(model: pin.Model) -> list[int]:
    """Joint ids (>= 1) that are no joint's parent."""
    parents = {int(p) for p in list(model.parents)[1:]}
    return [j for j in range(1, model.njoints) if j not in parents]


def find_feet(robot, hulls: HullPoints) -> Feet:
    """The lowest geometry-carrying leaf joint on each side in the neutral configuration.

    Raises:
        InputError: the robot has no geometry-carrying leaf on one side (not a legged humanoid).
    """
    model = robot.model
    world = hulls.world(model, model.createData(), robot.neutral())
    best = {1: (np.inf, -1), -1: (np.inf, -1)}
    for j in leaf_joints(model):
        sel = hulls.joint == j
        if not sel.any():
            continue
        z, y = world[sel, 2].min(), world[sel, 1].mean()
        side = 1 if y > 0 else -1
        if z < best[side][0]:
            best[side] = (z, j)
    if best[1][1] < 0 or best[-1][1] < 0:
        raise InputError(f"{robot.spec.description}: no leaf link with geometry on both sides of the robot; "
                         "expected a legged humanoid (z up, facing +x, left = +y)")
    names = []
    for j in (best[1][1], best[-1][1]):
        link = hulls.link[hulls.joint == j][0]
        names.append(hulls.link_names[int(link)])
    return Feet((int(best[1][1]), int(best[-1][1])), (names[0], names[1]))


@dataclass(frozen=True)
class FootTrack:
    """The lowest material point of one foot over a clip.

    Attributes:
        height: (T,) metres above the floor.
        velocity: (T, 3) m/s of the body-fixed point lowest at each frame.
        contact: (T,) bool.
    """

    height: np.ndarray
    velocity: np.ndarray
    contact: np.ndarray

    @property
    def slide_speed(self) -> np.ndarray:
        """(T,) horizontal speed of the lowest point, m/s."""
        return np.linalg.norm(self.velocity[:, :2], axis=1)


def track_foot(points: np.ndarray, fps: float, z_floor: float = 0.0, contact_height: float = 0.05,
               contact_vz: float = 0.3) -> FootTrack:
    """Lowest-point track of one foot from its world points (T, P, 3)."""
    p = np.asarray(points, dtype=float)
    T = len(p)
    i_star = p[:, :, 2].argmin(axis=1)
    rows = np.arange(T)
    height = p[rows, i_star, 2] - z_floor
    nxt, prv = np.minimum(rows + 1, T - 1), np.maximum(rows - 1, 0)
    if T < 2:
        vel = np.zeros((T, 3))
    else:
        span = (nxt - prv).astype(float)
        vel = (p[nxt, i_star] - p[prv, i_star]) * (fps / span)[:, None]
    window = np.stack([p[prv, i_star, 2], height + z_floor, p[nxt, i_star, 2]]) - z_floor
    return FootTrack(height, vel, _contact(window, vel, contact_height, contact_vz))


def _contact(window: np.ndarray, vel: np.ndarray, contact_height: float, contact_vz: float) -> np.ndarray:
    """(T,) contact from the heights (3, T) of the tracked point at t-1, t, t+1 and its velocity (T, 3)."""
    return (window < contact_height).all(axis=0) & (np.abs(vel[:, 2]) < contact_vz)


def track_rigid_foot(local: np.ndarray, R: np.ndarray, o: np.ndarray, fps: float, z_floor: float = 0.0,
                     contact_height: float = 0.05, contact_vz: float = 0.3, chunk: int = 256) -> FootTrack:
    """:func:`track_foot` for points ``local`` (P, 3) fixed to one joint with placements R (T, 3, 3), o (T, 3).

    The lowest point index ``i*(t)`` is found chunk by chunk; its neighbours' positions come from the
    stored placements, so memory stays ``chunk * P`` whatever the clip length.
    """
    T = len(R)
    i_star = np.empty(T, dtype=np.int64)
    for s in range(0, T, chunk):
        z = np.einsum("pk,tk->tp", local, R[s:s + chunk, 2, :]) + o[s:s + chunk, 2, None]
        i_star[s:s + chunk] = z.argmin(axis=1)
    l = local[i_star]  # (T, 3) the material point lowest at each frame
    rows = np.arange(T)
    at = lambda k: np.einsum("tij,tj->ti", R[k], l) + o[k]
    p = at(rows)
    height = p[:, 2] - z_floor
    nxt, prv = np.minimum(rows + 1, T - 1), np.maximum(rows - 1, 0)
    p_nxt, p_prv = at(nxt), at(prv)
    if T < 2:
        vel = np.zeros((T, 3))
    else:
        vel = (p_nxt - p_prv) * (fps / (nxt - prv).astype(float))[:, None]
    window = np.stack([p_prv[:, 2], p[:, 2], p_nxt[:, 2]]) - z_floor
    return FootTrack(height, vel, _contact(window, vel, contact_height, contact_vz))


def speed_stats(speeds: np.ndarray, empty: float = 0.0) -> dict:
    """mean, median, p95 and max of ``speeds`` (m/s); ``empty`` for each when there are none."""
    v = np.asarray(speeds, dtype=float)
    if not v.size:
        return {"mean": empty, "median": empty, "p95": empty, "max": empty}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def foot_sliding(tracks: dict[str, FootTrack]) -> dict:
    """Slide statistics over the contact frames of every foot: mean, median, p95, max (m/s), contact share."""
    speeds = np.concatenate([t.slide_speed[t.contact] for t in tracks.values()])
    out = {**speed_stats(speeds), "feet": {}}
    for name, t in tracks.items():
        s = t.slide_speed[t.contact]
        out["feet"][name] = {
            "contact_share": float(t.contact.mean()),
            "mean": float(s.mean()) if s.size else 0.0,
            "median_height_in_contact": float(np.median(t.height[t.contact])) if s.size else float("nan"),
        }
    return out
