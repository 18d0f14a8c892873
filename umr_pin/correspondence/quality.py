"""Quality measures of a Stage I correspondence.

* Height-normalised Chamfer (distances, not squared, so it reads as a fraction of the height)::

      C = ( mean_i min_j |a_i - b_j| + mean_j min_i |a_i - b_j| ) / (2 h)

* Coverage: the share of robot surface samples that have a correspondence point within
  ``threshold x h`` (default 3 % of the height). Low coverage means parts of the robot (a hand, a foot)
  received no slots and cannot be driven.
* Per-segment link statistics: for each human segment, which robot links its slots landed on.
* Semantic sanity (:func:`semantic_joint_sets`): the robot joints where a checked human segment
  belongs, from the kinematic-tree limb chains of :mod:`umr_pin.robot.limbs` (no link names):

  - ``leftHand`` / ``rightHand``: every joint in the subtree of that arm's elbow (forearm, wrist,
    hand, fingers), i.e. "beyond the elbow";
  - ``leftFoot`` / ``rightFoot``: every joint in the subtree of that leg's knee (shank, ankle, foot);
  - ``head``: the subtree of the head chain's first joint, plus the chest (the torso link above the
    shoulders, where the arms branch) when the robot has no head joint.

  A chain without a middle joint uses its last joint instead. With ``distal=True`` the hands and
  feet must land beyond the wrist / ankle instead (the subtree of the first joint after the elbow /
  knee): a stricter diagnostic, not the 95 % criterion (Anny's foot segment includes the ankle, which
  a robot carries on its shank).
* Uncovered links (:func:`uncovered_links`): links holding more than a share of the surface area
  (default 2 %) that received no correspondence point.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping

import numpy as np
from scipy.spatial import cKDTree

from umr_pin.errors import InputError
from umr_pin.sources.segments import INDEX, SEGMENTS

#: Default coverage radius as a fraction of the body height.
COVERAGE_THRESHOLD = 0.03
#: A link with more than this share of the surface area must receive correspondence points.
UNCOVERED_AREA_SHARE = 0.02
#: Human segments checked by the semantic sanity test.
CHECKED_SEGMENTS = ("leftHand", "rightHand", "leftFoot", "rightFoot", "head")


def _cloud(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
        raise InputError(f"{name} must be a non-empty (N, 3) array, got {x.shape}")
    return x


def normalized_chamfer(a: np.ndarray, b: np.ndarray, height: float) -> float:
    """Symmetric mean nearest-neighbour distance between (N, 3) ``a`` and (M, 3) ``b``, over 2 ``height``."""
    a, b = _cloud(a, "a"), _cloud(b, "b")
    if not height > 0:
        raise InputError(f"height must be positive, got {height}")
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return float((d_ab.mean() + d_ba.mean()) / (2.0 * height))


def coverage(surface_points: np.ndarray, correspondence_points: np.ndarray, height: float,
             threshold: float = COVERAGE_THRESHOLD) -> float:
    """Share in [0, 1] of ``surface_points`` (M, 3) within ``threshold * height`` of a correspondence point."""
    s, c = _cloud(surface_points, "surface_points"), _cloud(correspondence_points, "correspondence_points")
    d, _ = cKDTree(c).query(s)
    return float(np.mean(d <= threshold * height))


def segment_link_table(labels: np.ndarray, link_ids: np.ndarray, n_links: int) -> np.ndarray:
    """(19, n_links) int counts: row s, column l = slots of segment s bound to link l."""
    lab = np.asarray(labels, dtype=np.int64)
    link = np.asarray(link_ids, dtype=np.int64)
    if lab.shape != link.shape or lab.ndim != 1:
        raise InputError(f"labels and link_ids must be equal-length 1-D arrays, got {lab.shape}, {link.shape}")
    table = np.zeros((len(SEGMENTS), n_links), dtype=np.int64)
    np.add.at(table, (lab, link), 1)
    return table


def segment_link_share(labels: np.ndarray, link_ids: np.ndarray,
                       link_set: Mapping[str | int, Collection[int]]) -> dict[str, float]:
    """For each segment of ``link_set``, the share of its slots bound to one of the links it names.

    Args:
        labels: (N,) int segment label of each slot (the human side).
        link_ids: (N,) int robot link of each slot.
        link_set: segment (name or label) -> the link ids where that segment is expected, e.g.
            ``{"leftHand": {left_wrist_link, left_hand_link}}``.

    Returns:
        segment name -> share in [0, 1]; ``nan`` for a segment without slots.
    """
    lab = np.asarray(labels, dtype=np.int64)
    link = np.asarray(link_ids, dtype=np.int64)
    if lab.shape != link.shape:
        raise InputError(f"labels and link_ids must have the same shape, got {lab.shape}, {link.shape}")
    out: dict[str, float] = {}
    for seg, links in link_set.items():
        if isinstance(seg, str):
            if seg not in INDEX:
                raise InputError(f"segment_link_share: unknown segment {seg!r}; expected a name of SEGMENTS")
            idx, name = INDEX[seg], seg
        else:
            idx, name = int(seg), SEGMENTS[int(seg)]
        mine = lab == idx
        out[name] = float(np.isin(link[mine], np.fromiter(links, dtype=np.int64)).mean()) if mine.any() else float("nan")
    return out


def _subtree(model, top: int) -> set[int]:
    """Joint ``top`` and every joint below it in the Pinocchio tree."""
    out = {int(top)}
    for j in range(int(top) + 1, model.njoints):  # parents precede children in a Pinocchio model
        if model.parents[j] in out:
            out.add(j)
    return out


def semantic_joint_sets(model, limbs, distal: bool = False) -> dict[str, set[int]]:
    """Checked segment name -> the Pinocchio joint ids where its points belong (see the module docstring).

    Args:
        model: the robot's ``pinocchio.Model``.
        limbs: its :class:`umr_pin.robot.limbs.Limbs`.
        distal: hands beyond the wrist and feet beyond the ankle instead of beyond the elbow / knee.
    """
    def jid(name: str) -> int:
        return int(model.getJointId(name))

    def beyond_middle(chain) -> set[int]:
        if chain.middle is None:
            return _subtree(model, jid(chain.joints[-1]))
        i = chain.joints.index(chain.middle) + (1 if distal else 0)
        return _subtree(model, jid(chain.joints[min(i, len(chain.joints) - 1)]))

    out = {"leftHand": beyond_middle(limbs.left_arm), "rightHand": beyond_middle(limbs.right_arm),
           "leftFoot": beyond_middle(limbs.left_leg), "rightFoot": beyond_middle(limbs.right_leg)}
    if limbs.head is not None:
        out["head"] = _subtree(model, jid(limbs.head.joints[0]))
    else:
        chest = limbs.torso.joints[-1] if limbs.torso.joints else limbs.pelvis_joint
        out["head"] = {jid(chest)}
    return out


def uncovered_links(face_areas: np.ndarray, face_links: np.ndarray, point_links: np.ndarray,
                    share: float = UNCOVERED_AREA_SHARE) -> list[int]:
    """Links (ids as in ``face_links``) with more than ``share`` of the total area and no point.

    Args:
        face_areas: (F,) area of each surface triangle.
        face_links: (F,) int link of each triangle.
        point_links: (N,) int link of each correspondence point.
    """
    a = np.asarray(face_areas, dtype=float)
    fl = np.asarray(face_links, dtype=np.int64)
    if a.shape != fl.shape:
        raise InputError(f"face_areas and face_links must have the same shape, got {a.shape}, {fl.shape}")
    links, inverse = np.unique(fl, return_inverse=True)
    area = np.bincount(inverse.reshape(-1), weights=a, minlength=len(links))
    big = links[area > share * a.sum()]
    return sorted(int(x) for x in np.setdiff1d(big, np.asarray(point_links, dtype=np.int64)))
