"""Map the joint names of a BVH skeleton onto the canonical bones of Anny's ``cmu_mb`` rig.

Canonical bones (:data:`CANONICAL`, 31): the CMU MotionBuilder names, where ``LeftShoulder`` is the
clavicle and ``LeftArm`` the upper arm.  Known families (:data:`FAMILIES`) are tables
canonical -> source name; a skeleton is matched against every table (names compared
case-insensitively, after dropping a ``namespace:`` prefix such as ``mixamorig:``) and the family
whose names are most completely present wins.  A skeleton no table fits at least
:data:`FAMILY_MIN_SHARE` of is mapped by keywords (:func:`_keyword_mapping`).

Which source bone plays which canonical role when the rigs differ (documented choices):

* 3dsMax-friendly CMU: ``LeftCollar`` -> ``LeftShoulder`` (clavicle), ``LeftShoulder`` -> ``LeftArm``
  (upper arm), ``lowerback/Chest/Chest2`` -> ``LowerBack/Spine/Spine1``, ``lowerneck/Neck`` ->
  ``Neck/Neck1``, ``lhand/LFingers`` -> ``LeftFingerBase/LeftHandFinger1``.
* LAFAN1 and Mixamo have three spine bones and one neck bone: ``Spine/Spine1/Spine2`` ->
  ``LowerBack/Spine/Spine1``; ``Neck1`` and ``LHipJoint`` stay unmapped (the upper leg hangs from
  the hips directly).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass

from umr_pin.errors import InputError

log = logging.getLogger(__name__)

def _sided(side: str, part: str) -> str:
    short = side[0]  # "L" / "R"
    if part == "HipJoint":
        return f"{short}HipJoint"
    if part == "Thumb":
        return f"{short}Thumb"
    return f"{side}{part}"


#: The 31 bones of Anny's ``cmu_mb`` rig, parents first.
CANONICAL: tuple[str, ...] = (
    "Hips",
    *(_sided("Left", p) for p in ("HipJoint", "UpLeg", "Leg", "Foot", "ToeBase")),
    *(_sided("Right", p) for p in ("HipJoint", "UpLeg", "Leg", "Foot", "ToeBase")),
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    *(_sided("Left", p) for p in ("Shoulder", "Arm", "ForeArm", "Hand", "FingerBase", "HandFinger1", "Thumb")),
    *(_sided("Right", p) for p in ("Shoulder", "Arm", "ForeArm", "Hand", "FingerBase", "HandFinger1", "Thumb")),
)

#: Bones without which a skeleton cannot drive a body; ``"<spine>"`` stands for any of the spine bones.
ESSENTIAL: tuple[str, ...] = (
    "Hips", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg", "LeftFoot", "RightFoot",
    "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "LeftHand", "RightHand", "<spine>", "Head",
)
SPINE_BONES: tuple[str, ...] = ("LowerBack", "Spine", "Spine1")

#: A family is chosen when at least this share of its table's source names is present.
FAMILY_MIN_SHARE = 0.8


def _both_sides(center: dict[str, str], sided: dict[str, str]) -> dict[str, str]:
    """Expand a table written for the left side (``{side}``/``{s}`` placeholders) to both sides."""
    table = dict(center)
    for side, s in (("Left", "L"), ("Right", "R")):
        for part, source in sided.items():
            table[_sided(side, part)] = source.format(side=side, s=s, sl=s.lower())
    return table


#: Known families: canonical bone -> source joint name (compared case-insensitively, prefix dropped).
FAMILIES: dict[str, dict[str, str]] = {
    "cmu_mb": {name: name for name in CANONICAL},
    "cmu_3dsmax": _both_sides(
        {"Hips": "Hips", "LowerBack": "lowerback", "Spine": "Chest", "Spine1": "Chest2",
         "Neck": "lowerneck", "Neck1": "Neck", "Head": "Head"},
        {"HipJoint": "{s}HipJoint", "UpLeg": "{side}Hip", "Leg": "{side}Knee", "Foot": "{side}Ankle",
         "ToeBase": "{side}Toe", "Shoulder": "{side}Collar", "Arm": "{side}Shoulder", "ForeArm": "{side}Elbow",
         "Hand": "{side}Wrist", "FingerBase": "{sl}hand", "HandFinger1": "{s}Fingers", "Thumb": "{s}Thumb"}),
    "lafan1": _both_sides(
        {"Hips": "Hips", "LowerBack": "Spine", "Spine": "Spine1", "Spine1": "Spine2", "Neck": "Neck",
         "Head": "Head"},
        {"UpLeg": "{side}UpLeg", "Leg": "{side}Leg", "Foot": "{side}Foot", "ToeBase": "{side}Toe",
         "Shoulder": "{side}Shoulder", "Arm": "{side}Arm", "ForeArm": "{side}ForeArm", "Hand": "{side}Hand"}),
    "mixamo": _both_sides(
        {"Hips": "Hips", "LowerBack": "Spine", "Spine": "Spine1", "Spine1": "Spine2", "Neck": "Neck",
         "Head": "Head"},
        {"UpLeg": "{side}UpLeg", "Leg": "{side}Leg", "Foot": "{side}Foot", "ToeBase": "{side}ToeBase",
         "Shoulder": "{side}Shoulder", "Arm": "{side}Arm", "ForeArm": "{side}ForeArm", "Hand": "{side}Hand",
         "HandFinger1": "{side}HandMiddle1", "Thumb": "{side}HandThumb1"}),
}
#: Alternative source names accepted by a family (the CMU MotionBuilder release names its finger
#: ``LeftHandIndex1`` where Anny writes ``LeftHandFinger1``).
_ALIASES: dict[str, dict[str, tuple[str, ...]]] = {
    "cmu_mb": {"LeftHandFinger1": ("LeftHandIndex1",), "RightHandFinger1": ("RightHandIndex1",)},
}
#: Family reported for a Mixamo table match; its names carry this namespace prefix.
_MIXAMO_PREFIX = "mixamorig"


@dataclass(frozen=True)
class SkeletonMapping:
    """Which source joint plays each canonical bone.

    Attributes:
        family: ``"cmu_mb"``, ``"cmu_3dsmax"``, ``"lafan1"``, ``"mixamo"`` or ``"fallback"``.
        canonical_to_source: canonical bone name -> source joint name (exact spelling of the source).
        unmapped: canonical bones (in :data:`CANONICAL` order) with no source joint.
    """

    family: str
    canonical_to_source: dict[str, str]
    unmapped: tuple[str, ...]

    def source_indices(self, names: Sequence[str]) -> dict[str, int]:
        """Canonical bone -> index of its source joint in ``names``."""
        where = {n: i for i, n in enumerate(names)}
        return {c: where[s] for c, s in self.canonical_to_source.items()}


def _key(name: str) -> str:
    """Comparison key: the name without a ``namespace:`` prefix, case-folded."""
    return name.rsplit(":", 1)[-1].casefold()


def _is_end(name: str) -> bool:
    """End Sites and leaf markers (``Head_end``, ``HeadTop_End``, ``LeftToe_Nub``) never map."""
    return re.search(r"(_end\d*|end|nub|top)$", _key(name)) is not None


def _table_mapping(table: dict[str, str], aliases: dict[str, tuple[str, ...]],
                   by_key: dict[str, str]) -> tuple[dict[str, str], float]:
    found = {}
    for canonical, source in table.items():
        for candidate in (source, *aliases.get(canonical, ())):
            if _key(candidate) in by_key:
                found[canonical] = by_key[_key(candidate)]
                break
    return found, len(found) / len(table)


# ---------------------------------------------------------------- keyword fallback
#: Keyword (separators removed, lower case) -> canonical part, most specific first per part.
_LIMB_KEYWORDS: tuple[tuple[str, str], ...] = (
    ("upleg", "UpLeg"), ("upperleg", "UpLeg"), ("thigh", "UpLeg"), ("hip", "UpLeg"),
    ("knee", "Leg"), ("shin", "Leg"), ("lowerleg", "Leg"), ("calf", "Leg"), ("leg", "Leg"),
    ("ankle", "Foot"), ("foot", "Foot"),
    ("toebase", "ToeBase"), ("toes", "ToeBase"), ("toe", "ToeBase"), ("ball", "ToeBase"),
    ("clavicle", "Shoulder"), ("collar", "Shoulder"),
    ("upperarm", "Arm"), ("arm", "Arm"), ("shoulder", "Arm"),
    ("forearm", "ForeArm"), ("lowerarm", "ForeArm"), ("elbow", "ForeArm"),
    ("wrist", "Hand"), ("hand", "Hand"),
)
_SIDE_WORDS = (("left", "Left"), ("right", "Right"), ("l", "Left"), ("r", "Right"))


def _tails(name: str) -> list[str]:
    """Lower-case joins of the name's trailing words, longest first, trailing digits dropped.

    ``"Bip01 L Toe0"`` -> ``["bip01ltoe", "ltoe", "toe"]``; ``"thigh_l"`` -> ``["thighl", "l"]``.
    """
    words = [w for w in re.split(r"[\s_.\-|]+", _key(name)) if w]
    return [re.sub(r"\d+$", "", "".join(words[k:])) for k in range(len(words))]


def _limb(name: str) -> tuple[str, str, int] | None:
    """(side, part, keyword rank) of a limb joint name such as ``L_Thigh``, ``thigh.r``, ``LeftKnee``,
    ``Bip01 L UpperArm``: some trailing words of the name must read exactly side + keyword or
    keyword + side."""
    tails = _tails(name)
    for rank, (word, part) in enumerate(_LIMB_KEYWORDS):
        for side_word, side in _SIDE_WORDS:
            if side_word + word in tails or word + side_word in tails:
                return side, part, rank
    return None


def _keyword_mapping(names: Sequence[str]) -> dict[str, str]:
    """Map by keywords: sided limb names, then hips / spine / neck / head by their words, in file order."""
    best: dict[str, tuple[int, str]] = {}
    parts_seen: dict[str, set[str]] = {"Left": set(), "Right": set()}
    limbs = []
    for n in names:
        if _is_end(n):
            continue
        hit = _limb(n)
        if hit is not None:
            limbs.append((n, *hit))
            parts_seen[hit[0]].add(_LIMB_KEYWORDS[hit[2]][0])
    for n, side, part, rank in limbs:
        word = _LIMB_KEYWORDS[rank][0]
        # "shoulder" is the clavicle unless the side also has a clavicle/collar, or no upper arm name.
        if word == "shoulder" and not parts_seen[side] & {"clavicle", "collar"} \
                and parts_seen[side] & {"upperarm", "arm"}:
            part, rank = "Shoulder", len(_LIMB_KEYWORDS)
        canonical = _sided(side, part)
        if canonical not in best or rank < best[canonical][0]:
            best[canonical] = (rank, n)
    mapping = {c: n for c, (_, n) in best.items()}

    center = [n for n in names if not _is_end(n) and _limb(n) is None]
    flat = {n: re.sub(r"[\s_.\-]", "", _key(n)) for n in center}
    hips = [n for n in center if {"hips", "hip", "pelvis"} & set(_tails(n))]
    if hips:
        mapping["Hips"] = hips[0]
    spine = [n for n in center if re.search(r"spine|chest|back|torso|abdomen", flat[n])]
    roles = {1: ("Spine",), 2: ("Spine", "Spine1")}.get(len(spine), SPINE_BONES)
    for canonical, n in zip(roles, spine):
        mapping[canonical] = n
    necks = [n for n in center if "neck" in flat[n]]
    for canonical, n in zip(("Neck", "Neck1"), necks):
        mapping[canonical] = n
    heads = [n for n in center if "head" in _tails(n)]
    if heads:
        mapping["Head"] = heads[0]
    return mapping


def _missing_essential(mapping: dict[str, str]) -> list[str]:
    missing = []
    for bone in ESSENTIAL:
        if bone == "<spine>":
            if not any(b in mapping for b in SPINE_BONES):
                missing.append("a spine bone (" + "/".join(SPINE_BONES) + ")")
        elif bone not in mapping:
            missing.append(bone)
    return missing


def map_skeleton(names: Sequence[str], source: str = "skeleton") -> SkeletonMapping:
    """Detect the skeleton family of ``names`` and map them onto :data:`CANONICAL`.

    Args:
        names: joint names of the source skeleton (End Sites may be included; they never map).
        source: what to call the skeleton in error messages (e.g. the file path).

    Raises:
        InputError: when an essential bone (:data:`ESSENTIAL`) has no source joint.
    """
    by_key: dict[str, str] = {}
    for n in names:
        by_key.setdefault(_key(n), n)
    scored = []
    for family, table in FAMILIES.items():
        found, share = _table_mapping(table, _ALIASES.get(family, {}), by_key)
        scored.append((share, family, found))
    share, family, mapping = max(scored, key=lambda s: s[0])  # first family wins a tie
    if share < FAMILY_MIN_SHARE:
        family, mapping = "fallback", _keyword_mapping(names)
    elif family in ("lafan1", "mixamo"):
        prefixed = any(_key(n) != n.casefold() and n.casefold().startswith(_MIXAMO_PREFIX)
                       for n in mapping.values())
        if prefixed:
            family = "mixamo"
    missing = _missing_essential(mapping)
    if missing:
        raise InputError(f"{source}: the skeleton ({family} names) has no joint for the essential bones "
                         f"{', '.join(missing)}; rename its joints to a known family (CMU, LAFAN1, Mixamo)")
    ordered = {c: mapping[c] for c in CANONICAL if c in mapping}
    unmapped = tuple(c for c in CANONICAL if c not in mapping)
    log.info("%s: %s skeleton, %d of %d canonical bones mapped%s", source, family, len(ordered), len(CANONICAL),
             f" (unmapped: {', '.join(unmapped)})" if unmapped else "")
    return SkeletonMapping(family=family, canonical_to_source=ordered, unmapped=unmapped)
