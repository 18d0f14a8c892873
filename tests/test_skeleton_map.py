"""Skeleton families: hand-written name lists of each family map onto the canonical cmu_mb bones."""

from __future__ import annotations

import pytest

from umr_pin.errors import InputError
from umr_pin.sources.skeleton_map import CANONICAL, map_skeleton

SIDES = ("Left", "Right")

CMU_MB = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeBase_end",
          "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToeBase_end",
          "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head", "Head_end",
          "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb",
          "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1", "RThumb"]

CMU_3DSMAX = ["Hips", "LHipJoint", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "LeftToe_end",
              "RHipJoint", "RightHip", "RightKnee", "RightAnkle", "RightToe", "RightToe_end",
              "lowerback", "Chest", "Chest2", "lowerneck", "Neck", "Head", "Head_end",
              "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "lhand", "LFingers", "LThumb",
              "RightCollar", "RightShoulder", "RightElbow", "RightWrist", "rhand", "RFingers", "RThumb"]

LAFAN1 = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg", "RightFoot", "RightToe",
          "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
          "RightShoulder", "RightArm", "RightForeArm", "RightHand"]

MIXAMO = ["mixamorig:" + n for n in (
    "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "HeadTop_End",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandThumb1", "LeftHandThumb2",
    "LeftHandIndex1", "LeftHandMiddle1", "LeftHandMiddle2",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandThumb1", "RightHandThumb2",
    "RightHandIndex1", "RightHandMiddle1", "RightHandMiddle2",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToe_End",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToe_End")]


def test_cmu_motionbuilder_maps_every_bone_to_itself():
    m = map_skeleton(CMU_MB)
    assert m.family == "cmu_mb"
    assert m.unmapped == ()
    for c in CANONICAL:
        expected = c.replace("HandFinger1", "HandIndex1")  # the MB release spells the finger this way
        assert m.canonical_to_source[c] == expected


def test_cmu_3dsmax_shifts_the_shoulder_names():
    m = map_skeleton(CMU_3DSMAX)
    assert m.family == "cmu_3dsmax"
    assert m.unmapped == ()
    expected = {"LeftShoulder": "LeftCollar", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftElbow",
                "LeftHand": "LeftWrist", "LeftUpLeg": "LeftHip", "LeftLeg": "LeftKnee", "LeftFoot": "LeftAnkle",
                "LeftToeBase": "LeftToe", "RightArm": "RightShoulder", "RightFingerBase": "rhand",
                "RightHandFinger1": "RFingers", "LowerBack": "lowerback", "Spine": "Chest", "Spine1": "Chest2",
                "Neck": "lowerneck", "Neck1": "Neck", "Head": "Head", "LHipJoint": "LHipJoint"}
    for c, s in expected.items():
        assert m.canonical_to_source[c] == s, c


def test_lafan1_maps_three_spine_bones_and_leaves_the_rest_unmapped():
    m = map_skeleton(LAFAN1)
    assert m.family == "lafan1"
    assert m.canonical_to_source["LowerBack"] == "Spine"
    assert m.canonical_to_source["Spine1"] == "Spine2"
    assert m.canonical_to_source["LeftToeBase"] == "LeftToe"
    assert m.canonical_to_source["RightArm"] == "RightArm"
    assert set(m.unmapped) == {"LHipJoint", "RHipJoint", "Neck1", "LeftFingerBase", "LeftHandFinger1", "LThumb",
                               "RightFingerBase", "RightHandFinger1", "RThumb"}


def test_mixamo_keeps_the_prefixed_source_names():
    m = map_skeleton(MIXAMO)
    assert m.family == "mixamo"
    assert m.canonical_to_source["Hips"] == "mixamorig:Hips"
    assert m.canonical_to_source["LeftToeBase"] == "mixamorig:LeftToeBase"
    assert m.canonical_to_source["LThumb"] == "mixamorig:LeftHandThumb1"
    assert m.canonical_to_source["Spine"] == "mixamorig:Spine1"
    assert "LeftFingerBase" in m.unmapped and "LeftHip" not in m.canonical_to_source.values()


def test_names_are_compared_without_case():
    m = map_skeleton([n.upper() for n in CMU_3DSMAX])
    assert m.family == "cmu_3dsmax"
    assert m.canonical_to_source["LeftArm"] == "LEFTSHOULDER"


def test_fallback_maps_unreal_style_names_and_reports_what_it_missed():
    names = ["root", "pelvis", "spine_01", "spine_02", "spine_03", "neck_01", "head",
             *[f"{part}_{s}" for s in ("l", "r") for part in
               ("clavicle", "upperarm", "lowerarm", "hand", "thigh", "calf", "foot", "ball")]]
    m = map_skeleton(names)
    assert m.family == "fallback"
    c2s = m.canonical_to_source
    assert c2s["Hips"] == "pelvis"
    assert (c2s["LowerBack"], c2s["Spine"], c2s["Spine1"]) == ("spine_01", "spine_02", "spine_03")
    assert c2s["LeftShoulder"] == "clavicle_l" and c2s["LeftArm"] == "upperarm_l"
    assert c2s["RightForeArm"] == "lowerarm_r" and c2s["RightHand"] == "hand_r"
    assert c2s["LeftUpLeg"] == "thigh_l" and c2s["RightLeg"] == "calf_r" and c2s["LeftFoot"] == "foot_l"
    assert c2s["Head"] == "head" and c2s["Neck"] == "neck_01"
    assert c2s["LeftToeBase"] == "ball_l"
    assert set(m.unmapped) == {"LHipJoint", "RHipJoint", "Neck1", "LeftFingerBase", "LeftHandFinger1", "LThumb",
                               "RightFingerBase", "RightHandFinger1", "RThumb"}


def test_fallback_reads_shoulder_as_upper_arm_when_a_collar_exists():
    names = ["Pelvis", "Spine", "Chest", "Neck", "Head"]
    for s in "LR":
        names += [f"{s}_Hip", f"{s}_Knee", f"{s}_Ankle", f"{s}_Toe", f"{s}_Collar", f"{s}_Shoulder",
                  f"{s}_Elbow", f"{s}_Wrist"]
    m = map_skeleton(names)
    assert m.family == "fallback"
    c2s = m.canonical_to_source
    assert c2s["LeftShoulder"] == "L_Collar" and c2s["LeftArm"] == "L_Shoulder"
    assert c2s["RightUpLeg"] == "R_Hip" and c2s["RightToeBase"] == "R_Toe" and c2s["LeftHand"] == "L_Wrist"
    assert (c2s["Spine"], c2s["Spine1"]) == ("Spine", "Chest")
    assert "LowerBack" in m.unmapped and "Neck1" in m.unmapped


def test_fallback_reads_shoulder_as_clavicle_next_to_an_upper_arm():
    names = ["hips", "spine", "head"]
    for side in ("left", "right"):
        names += [f"{side}_thigh", f"{side}_shin", f"{side}_foot", f"{side}_shoulder", f"{side}_upperarm",
                  f"{side}_forearm", f"{side}_hand"]
    m = map_skeleton(names)
    assert m.canonical_to_source["LeftShoulder"] == "left_shoulder"
    assert m.canonical_to_source["LeftArm"] == "left_upperarm"


def test_fallback_reads_3dsmax_biped_names():
    names = ["Bip01", "Bip01 Pelvis", "Bip01 Spine", "Bip01 Spine1", "Bip01 Neck", "Bip01 Head", "Bip01 HeadNub"]
    for s in "LR":
        names += [f"Bip01 {s} {part}" for part in ("Thigh", "Calf", "Foot", "Toe0", "Toe0Nub", "Clavicle",
                                                  "UpperArm", "Forearm", "Hand")]
    m = map_skeleton(names)
    c2s = m.canonical_to_source
    assert m.family == "fallback"
    assert c2s["Hips"] == "Bip01 Pelvis" and c2s["Head"] == "Bip01 Head"
    assert c2s["LeftUpLeg"] == "Bip01 L Thigh" and c2s["RightLeg"] == "Bip01 R Calf"
    assert c2s["LeftToeBase"] == "Bip01 L Toe0" and c2s["RightShoulder"] == "Bip01 R Clavicle"
    assert c2s["LeftArm"] == "Bip01 L UpperArm" and c2s["LeftForeArm"] == "Bip01 L Forearm"
    assert (c2s["Spine"], c2s["Spine1"]) == ("Bip01 Spine", "Bip01 Spine1")


def test_missing_essential_bones_are_listed():
    names = [n for n in CMU_3DSMAX if n not in ("LeftWrist", "Head", "RightKnee")]
    with pytest.raises(InputError) as err:
        map_skeleton(names, source="walk.bvh")
    msg = str(err.value)
    assert "walk.bvh" in msg
    for bone in ("LeftHand", "Head", "RightLeg"):
        assert bone in msg
    assert "LeftFoot" not in msg


def test_no_spine_bone_is_an_error():
    names = [n for n in LAFAN1 if not n.startswith("Spine")]
    with pytest.raises(InputError, match="spine"):
        map_skeleton(names)


def test_source_indices_point_into_the_name_list():
    m = map_skeleton(CMU_3DSMAX)
    idx = m.source_indices(CMU_3DSMAX)
    for c, i in idx.items():
        assert CMU_3DSMAX[i] == m.canonical_to_source[c]
    assert set(idx) == set(CANONICAL)
