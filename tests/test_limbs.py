"""Limb chains from the kinematic tree (umr_pin.robot.limbs).

Every registry robot is loaded from a copy of its URDF without <visual>/<collision> (the chains only
need the tree, and the copy loads in milliseconds).  A renamed copy of the G1 checks that no names
are needed; a one-armed stick figure checks the error.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import InputError
from umr_pin.robot import RobotModel, list_ids, resolve
from umr_pin.robot.limbs import find_limbs


def _kinematic_copy(rid: str, folder, rename: bool = False) -> tuple[RobotModel, dict[str, str]]:
    """RobotModel of registry robot ``rid`` from its URDF without geometry, and the name mapping.

    With ``rename`` every joint and link is called n<k> (the mapping gives old -> new names).
    """
    spec = resolve(rid)
    root = ET.parse(spec.description).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    text = ET.tostring(root, encoding="unicode")
    limits = dict(spec.joint_limits)
    tpose = dict(spec.tpose)
    mapping = {}
    if rename:
        names = [j.get("name") for j in root.iter("joint")] + [lk.get("name") for lk in root.iter("link")]
        mapping = {n: f"n{k}" for k, n in enumerate(names)}
        text = re.sub(r'"([^"]+)"', lambda m: f'"{mapping.get(m.group(1), m.group(1))}"', text)
        limits = {mapping[k]: v for k, v in limits.items()}
        tpose = {mapping[k]: v for k, v in tpose.items()}
    path = folder / f"{rid}{'_renamed' if rename else ''}.urdf"
    path.write_text(text)
    return RobotModel(dataclasses.replace(spec, description=path, joint_limits=limits, tpose=tpose,
                                          config_path=None)), mapping


@pytest.fixture(scope="module")
def kinematic(tmp_path_factory):
    folder = tmp_path_factory.mktemp("kinematic")
    cache = {}

    def get(rid, rename=False, with_mapping=False):
        if (rid, rename) not in cache:
            cache[rid, rename] = _kinematic_copy(rid, folder, rename)
        return cache[rid, rename] if with_mapping else cache[rid, rename][0]

    return get


def _neutral_positions(robot):
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.neutral())
    return {robot.model.names[j]: np.array(data.oMi[j].translation) for j in range(1, robot.model.njoints)}


def _is_path(model, names):
    """Each joint's parent is the previous joint of the chain."""
    ids = [model.getJointId(n) for n in names]
    return all(model.parents[b] == a for a, b in itertools.pairwise(ids))


@pytest.mark.parametrize("rid", list_ids())
def test_chains_are_tree_paths_on_the_right_side(kinematic, rid):
    robot = kinematic(rid)
    limbs = find_limbs(robot)
    model = robot.model
    pos = _neutral_positions(robot)
    for chain in limbs.chains():
        assert _is_path(model, chain.joints), chain.name
        assert len(chain.links) == len(chain.joints)
    for chain in limbs.legs + limbs.arms:
        assert len(chain.joints) >= 3
        assert np.sign(pos[chain.end][1]) == chain.side, chain.name  # left = +y after the base rotation
        order = [chain.joints.index(chain.root), chain.joints.index(chain.middle), chain.joints.index(chain.end)]
        assert order == sorted(order) and len(set(order)) == 3, chain.name
    # legs end lowest: no joint outside the legs is below the higher ankle
    ankle_z = max(pos[leg.end][2] for leg in limbs.legs)
    in_legs = set(limbs.left_leg.joints + limbs.right_leg.joints)
    assert all(p[2] > ankle_z for n, p in pos.items() if n not in in_legs and n != "universe")
    # chains are disjoint, and all hang from the pelvis joint
    joints = [j for c in limbs.chains() for j in c.joints]
    assert len(joints) == len(set(joints))
    pelvis = model.getJointId(limbs.pelvis_joint)
    for chain in limbs.chains():
        j = model.getJointId(chain.joints[0]) if chain.joints else pelvis
        while j not in (0, pelvis):
            j = model.parents[j]
        assert j == pelvis, chain.name
    # arms leave the torso at the chest: both arm roots' parent is the torso's last joint (or the pelvis)
    chest = model.getJointId(limbs.torso.joints[-1]) if limbs.torso.joints else pelvis
    for arm in limbs.arms:
        j = model.getJointId(arm.joints[0])
        assert model.parents[j] == chest
    # the pelvis link is the body of the pelvis joint
    assert model.frames[model.getFrameId(limbs.pelvis)].parentJoint == pelvis


@pytest.mark.parametrize("rid", ["g1", "g1_hands", "talos", "gr1t2"])
def test_no_names_needed(kinematic, rid):
    """Renaming every joint and link (n0, n1 ...) gives the same chains, elbows and knees included.

    (Not the human: without names its clavicle joint would be taken for the shoulder; the name is
    the tie-break there.)
    """
    named = find_limbs(kinematic(rid))
    robot, mapping = kinematic(rid, rename=True, with_mapping=True)
    renamed = find_limbs(robot)
    assert mapping[named.pelvis] == renamed.pelvis
    for ca, cb in zip(named.chains(), renamed.chains()):
        assert [mapping[j] for j in ca.joints] == list(cb.joints), ca.name
        assert mapping[ca.end_link] == cb.end_link
        # the geometric shoulder/elbow/wrist (hip/knee/ankle) of the renamed model are the named ones
        for key in ("root", "middle", "end") if ca.middle else ("end",):
            assert mapping[getattr(ca, key)] == getattr(cb, key), (ca.name, key)


def test_g1_known_chains(kinematic):
    limbs = find_limbs(kinematic("g1"))
    assert limbs.pelvis == "pelvis"
    assert limbs.left_arm.root == "left_shoulder_pitch_joint"
    assert limbs.left_arm.middle == "left_elbow_joint"
    assert limbs.right_leg.middle == "right_knee_joint"
    assert limbs.right_leg.end_link == "right_ankle_roll_link"
    assert limbs.torso.end_link == "torso_link"
    assert limbs.head is None  # the G1 head is part of the torso link


_STICK = """<robot name="stick">
  <link name="pelvis"/>
  {joints}
</robot>"""


def _stick_urdf(arms: tuple[int, ...]) -> str:
    """A stick humanoid without geometry: two 3-joint legs and the arms of the given sides."""
    parts = []

    def chain(prefix, parent, origin, step, n=3):
        prev = parent
        for k in range(n):
            name = f"{prefix}{k}"
            xyz = origin if k == 0 else step
            parts.append(f'<link name="{name}_link"/><joint name="{name}" type="revolute">'
                         f'<parent link="{prev}"/><child link="{name}_link"/>'
                         f'<origin xyz="{xyz}"/><axis xyz="1 0 0"/>'
                         f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>')
            prev = f"{name}_link"

    chain("ll", "pelvis", "0 0.1 -0.05", "0 0 -0.4")
    chain("rl", "pelvis", "0 -0.1 -0.05", "0 0 -0.4")
    for s in arms:
        chain("la" if s > 0 else "ra", "pelvis", f"0 {0.2 * s} 0.5", "0 0 -0.25")
    return _STICK.format(joints="\n  ".join(parts))


def test_stick_figure_and_missing_arm(tmp_path):
    path = tmp_path / "stick.urdf"
    path.write_text(_stick_urdf((1, -1)))
    limbs = find_limbs(RobotModel.load(path))
    assert limbs.left_arm.joints == ("la0", "la1", "la2") and limbs.right_leg.joints == ("rl0", "rl1", "rl2")
    assert limbs.torso.joints == () and limbs.torso.end_link == limbs.pelvis == "pelvis"
    path.write_text(_stick_urdf((1,)))
    with pytest.raises(InputError, match="no right arm"):
        find_limbs(RobotModel.load(path))
