"""Limb chains of a humanoid, found from its kinematic tree (names are only tie-breaks).

In the neutral configuration (:meth:`RobotModel.neutral`: z up, facing +x, left = +y) the joint tree
is cut into six chains:

* **legs**: the lowest leaf joint with y > 0 (left) and with y < 0 (right).  The *pelvis* joint is
  the lowest common ancestor (LCA) of the two; a leg is the path pelvis -> leaf without the pelvis.
* **arms**: the remaining leaves whose lateral offset ``side * y`` exceeds half the smallest ankle
  half-width; the arm *end* (wrist) is the LCA of a side's leaves (fingers hang below it), the
  *chest* is the LCA of both wrists, and an arm is the path chest -> wrist without the chest.
* **torso**: the path pelvis -> chest without the pelvis (may be empty: arms on the root body).
* **head**: the other leaves (near the mid-plane); the head end is their LCA, the chain is the path
  from where it leaves the arm/torso tree to that end.  ``None`` when the head has no joint (G1).

Key joints of a chain (``root`` / ``middle`` / ``end`` = shoulder/elbow/wrist or hip/knee/ankle):
a joint named ``*shoulder*``/``*hip*`` and ``*elbow*``/``*knee*`` if present (first such joint);
otherwise the first joint and the joint whose cumulative path length s_j along the chain's joint
origins is closest to half the total S (upper arm and forearm have similar lengths).  The end is
the chain's last joint.  Links are BODY frames (URDF link names); joints are scalar joint names.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError

log = logging.getLogger(__name__)

_ROOT_HINTS = {"arm": ("shoulder",), "leg": ("hip",)}
_MIDDLE_HINTS = {"arm": ("elbow",), "leg": ("knee",)}


@dataclass(frozen=True)
class Chain:
    """One limb: scalar joints from the body outwards and their links.

    Attributes:
        name: ``left_leg``, ``right_arm``, ``torso``, ``head`` ...
        side: +1 left (+y), -1 right, 0 on the mid-plane.
        joints: joint names from the trunk outwards.
        links: the BODY frame (link) moved by each joint, same order.
        root, middle, end: shoulder/hip, elbow/knee (None for chains of fewer than 3 joints)
            and wrist/ankle joint names; for torso/head root and end are the first/last joint.
        end_link: the link at the end of the chain (hand, foot, chest, head).
    """

    name: str
    side: int
    joints: tuple[str, ...]
    links: tuple[str, ...]
    root: str | None
    middle: str | None
    end: str | None
    end_link: str


@dataclass(frozen=True)
class Limbs:
    """The six chains and the pelvis of a humanoid (see the module docstring for the rules).

    Attributes:
        pelvis: the link of the joint where the legs branch (the root body for most robots);
            Stage I centres the robot cloud there.
        pelvis_joint: that joint's name (``root_joint`` when the legs hang from the free flyer).
        left_leg, right_leg, left_arm, right_arm, torso: chains; torso may have no joints.
        head: chain, or None when the head is rigid with the torso.
    """

    pelvis: str
    pelvis_joint: str
    left_leg: Chain
    right_leg: Chain
    left_arm: Chain
    right_arm: Chain
    torso: Chain
    head: Chain | None

    @property
    def legs(self) -> tuple[Chain, Chain]:
        return self.left_leg, self.right_leg

    @property
    def arms(self) -> tuple[Chain, Chain]:
        return self.left_arm, self.right_arm

    def chains(self) -> tuple[Chain, ...]:
        """Every chain that exists: legs, arms, torso, head."""
        out = (self.left_leg, self.right_leg, self.left_arm, self.right_arm, self.torso)
        return out + ((self.head,) if self.head is not None else ())


# --------------------------------------------------------------------------------------- tree helpers
def _path(model: pin.Model, jid: int) -> list[int]:
    """Joint ids from the free flyer (1) down to ``jid``, inclusive."""
    out = []
    while jid > 0:
        out.append(jid)
        jid = model.parents[jid]
    return out[::-1]


def _lca(model: pin.Model, ids: list[int]) -> int:
    """Lowest common ancestor of joint ids (a joint is its own ancestor)."""
    paths = [_path(model, j) for j in ids]
    common = 1
    for level in zip(*paths):
        if all(j == level[0] for j in level):
            common = level[0]
        else:
            break
    return common


def _below(model: pin.Model, top: int, jid: int) -> list[int]:
    """Joint ids on the path strictly below ``top`` down to ``jid``."""
    p = _path(model, jid)
    return p[p.index(top) + 1:]


def _body_of(model: pin.Model, jid: int) -> str:
    """The first BODY frame attached to joint ``jid`` (its URDF child link)."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint == jid:
            return f.name
    return model.names[jid]


def _key_joints(model: pin.Model, kind: str, ids: list[int], pos: np.ndarray) -> tuple[int, int | None, int]:
    """(root, middle, end) joint ids of a limb chain; see the module docstring."""
    names = [model.names[j].lower() for j in ids]

    def hinted(hints, start=0):
        for k in range(start, len(ids)):
            if any(h in names[k] for h in hints):
                return k
        return None

    r = hinted(_ROOT_HINTS[kind])
    r = 0 if r is None else r
    m = hinted(_MIDDLE_HINTS[kind], r + 1)
    if m is None or m >= len(ids) - 1:
        m = None
        if len(ids) - r >= 3:
            seg = np.linalg.norm(np.diff(pos[r:], axis=0), axis=1)
            s = np.concatenate([[0.0], np.cumsum(seg)])
            inner = np.arange(1, len(s) - 1)
            m = r + int(inner[np.argmin(np.abs(s[inner] - 0.5 * s[-1]))])
    return ids[r], (ids[m] if m is not None else None), ids[-1]


def _chain(model: pin.Model, name: str, side: int, ids: list[int], end_link_joint: int,
           pos_of: dict[int, np.ndarray], kind: str | None) -> Chain:
    names = tuple(model.names[j] for j in ids)
    links = tuple(_body_of(model, j) for j in ids)
    if kind is not None and ids:
        r, m, e = _key_joints(model, kind, ids, np.array([pos_of[j] for j in ids]))
        root, middle, end = model.names[r], (model.names[m] if m is not None else None), model.names[e]
    else:
        root, middle, end = (names[0], None, names[-1]) if ids else (None, None, None)
    return Chain(name=name, side=side, joints=names, links=links, root=root, middle=middle, end=end,
                 end_link=_body_of(model, end_link_joint))


# ------------------------------------------------------------------------------------------ public
def find_limbs(robot) -> Limbs:
    """The limb chains of ``robot`` (a :class:`~umr_pin.robot.model.RobotModel`) from its tree.

    Raises:
        InputError: naming the description when it has no two legs or no two arms.
    """
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, robot.neutral())
    pos = {j: np.array(data.oMi[j].translation) for j in range(1, model.njoints)}
    children = {j: [] for j in range(model.njoints)}
    for j in range(2, model.njoints):
        children[model.parents[j]].append(j)
    leaves = [j for j in range(2, model.njoints) if not children[j]]
    src = robot.spec.config_path or robot.spec.description

    by_height = sorted(leaves, key=lambda j: (pos[j][2], j))
    legs = {}
    for s in (1, -1):
        cand = [j for j in by_height if s * pos[j][1] > 1e-4]
        if not cand:
            raise InputError(f"{src}: found no {'left' if s > 0 else 'right'} leg "
                             "(no leaf joint with y {} 0 in the neutral pose)".format(">" if s > 0 else "<"))
        legs[s] = cand[0]
    pelvis = _lca(model, [legs[1], legs[-1]])
    leg_ids = {s: _below(model, pelvis, legs[s]) for s in legs}
    in_legs = {j for s in legs for j in _subtree(children, leg_ids[s][0])}
    rest = [j for j in leaves if j not in in_legs]

    half_width = min(abs(pos[legs[1]][1]), abs(pos[legs[-1]][1]))
    delta = 0.5 * half_width
    arm_ends = {}
    for s in (1, -1):
        side_leaves = [j for j in rest if s * pos[j][1] > delta]
        if not side_leaves:
            raise InputError(f"{src}: found no {'left' if s > 0 else 'right'} arm "
                             f"(no leaf joint beyond {delta:.3f} m {'left' if s > 0 else 'right'} of the mid-plane)")
        arm_ends[s] = _lca(model, side_leaves)
    chest = _lca(model, [arm_ends[1], arm_ends[-1]])
    if chest in in_legs:
        raise InputError(f"{src}: the arms branch from a leg; not a humanoid tree")
    arm_ids = {s: _below(model, chest, arm_ends[s]) for s in arm_ends}
    if not arm_ids[1] or not arm_ids[-1]:
        raise InputError(f"{src}: could not separate the two arms in the kinematic tree")
    torso_ids = _below(model, pelvis, chest) if chest != pelvis else []
    in_arms = {j for s in arm_ids for j in _subtree(children, arm_ids[s][0])}
    head_leaves = [j for j in rest if j not in in_arms and pos[j][2] > pos[chest][2]]
    head = None
    if head_leaves:
        head_end = _lca(model, head_leaves)
        start = _lca(model, [head_end, arm_ends[1]])
        head_ids = _below(model, start, head_end)
        if head_ids:
            head = _chain(model, "head", 0, head_ids, head_end, pos, None)

    out = Limbs(
        pelvis=_body_of(model, pelvis), pelvis_joint=model.names[pelvis],
        left_leg=_chain(model, "left_leg", 1, leg_ids[1], legs[1], pos, "leg"),
        right_leg=_chain(model, "right_leg", -1, leg_ids[-1], legs[-1], pos, "leg"),
        left_arm=_chain(model, "left_arm", 1, arm_ids[1], arm_ends[1], pos, "arm"),
        right_arm=_chain(model, "right_arm", -1, arm_ids[-1], arm_ends[-1], pos, "arm"),
        torso=_chain(model, "torso", 0, torso_ids, chest, pos, None),
        head=head,
    )
    log.debug("limbs of %s: %s", robot.spec.id, out)
    return out


def _subtree(children: dict[int, list[int]], top: int) -> list[int]:
    """``top`` and every joint below it."""
    out, stack = [], [top]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(children[j])
    return out
