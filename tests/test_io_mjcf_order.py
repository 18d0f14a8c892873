"""Tests of umr_pin.io.mjcf_order: MuJoCo's scalar-joint order read from the XML alone."""

from __future__ import annotations

import pytest

from umr_pin.errors import InputError
from umr_pin.io.mjcf_order import mjcf_joint_names

MJCF = """<mujoco model="toy">
  <default>
    <joint damping="1"/>
    <default class="rail"><joint type="slide"/></default>
    <default class="balls"><joint type="ball"/>
      <default class="inner"><joint damping="2"/></default>
    </default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="pelvis" pos="0 0 1">
      <freejoint name="root"/>
      <body name="left_thigh">
        <joint name="left_hip_pitch" axis="0 1 0"/>
        <joint name="left_hip_roll" type="hinge" axis="1 0 0"/>
        <body name="left_shin"><joint name="left_knee" axis="0 1 0"/></body>
      </body>
      <body name="neck" childclass="balls">
        <joint name="neck_ball"/>
        <joint name="neck_inner" class="inner"/>
        <joint name="neck_nod" type="hinge"/>
      </body>
      <include file="arm.xml"/>
      <body name="right_thigh">
        <joint name="right_hip_pitch" axis="0 1 0"/>
        <joint name="right_rail" class="rail"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
ARM = """<mujoco>
  <body name="arm"><joint name="shoulder" axis="0 1 0"/><joint name="arm_free" type="free"/></body>
</mujoco>
"""


@pytest.fixture
def toy_mjcf(tmp_path):
    (tmp_path / "arm.xml").write_text(ARM)
    path = tmp_path / "toy.xml"
    path.write_text(MJCF)
    return path


def test_document_order_of_hinge_and_slide_joints(toy_mjcf):
    # free and ball joints (also through default classes and their nesting) are skipped;
    # the included arm sits where its <include> is
    assert mjcf_joint_names(toy_mjcf) == (
        "left_hip_pitch", "left_hip_roll", "left_knee", "neck_nod", "shoulder", "right_hip_pitch", "right_rail")


def test_type_filter(toy_mjcf):
    assert mjcf_joint_names(toy_mjcf, types=("slide",)) == ("right_rail",)
    assert mjcf_joint_names(toy_mjcf, types=("ball",)) == ("neck_ball", "neck_inner")


def test_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint/></body></worldbody></mujoco>")
    with pytest.raises(InputError, match=r"bad\.xml.*no name"):
        mjcf_joint_names(bad)
    urdf = tmp_path / "robot.urdf"
    urdf.write_text("<robot name='r'><link name='a'/></robot>")
    with pytest.raises(InputError, match=r"robot\.urdf.*<mujoco>"):
        mjcf_joint_names(urdf)
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody>")
    with pytest.raises(InputError, match=r"broken\.xml"):
        mjcf_joint_names(broken)
    with pytest.raises(InputError, match="not found"):
        mjcf_joint_names(tmp_path / "missing.xml")
    dup = tmp_path / "dup.xml"
    dup.write_text("<mujoco><worldbody><body><joint name='a'/></body><body><joint name='a'/></body>"
                   "</worldbody></mujoco>")
    with pytest.raises(InputError, match="more than once"):
        mjcf_joint_names(dup)
