"""The 19-segment body schema of the reference (``smplx_55_to_19_upper_arm_v1``), its adjacency
and per-segment Stage II costs (reference section 2.4).

"UpperArm" is the proximal 30 % of the upper arm (by lateral distance in the T-pose); "Arm" is the
distal 70 %.  Costs are quadratic weights: every residual row is scaled by sqrt(cost).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SEGMENTS: tuple[str, ...] = (
    "torso", "hips", "head",
    "leftShoulder", "rightShoulder",
    "leftUpperArm", "rightUpperArm",
    "leftArm", "rightArm",
    "leftForeArm", "rightForeArm",
    "leftHand", "rightHand",
    "leftUpLeg", "rightUpLeg",
    "leftLeg", "rightLeg",
    "leftFoot", "rightFoot",
)
#: Segment name -> label index.
INDEX: dict[str, int] = {name: i for i, name in enumerate(SEGMENTS)}

#: Proximal share of the upper arm labelled "UpperArm" (reference: 0 - 0.3).
UPPER_ARM_SPLIT = 0.3


def mirror(name: str) -> str:
    """The segment's left/right twin (itself for torso, hips, head)."""
    if name.startswith("left"):
        return "right" + name[4:]
    if name.startswith("right"):
        return "left" + name[5:]
    return name


def _chain_pairs() -> list[tuple[str, str]]:
    pairs = [("head", "torso"), ("torso", "hips")]
    for side in ("left", "right"):
        pairs += [
            (f"{side}Hand", f"{side}ForeArm"), (f"{side}ForeArm", f"{side}Arm"),
            (f"{side}Arm", f"{side}UpperArm"), (f"{side}UpperArm", f"{side}Shoulder"),
            (f"{side}Arm", f"{side}Shoulder"), (f"{side}Shoulder", "torso"),
            ("hips", f"{side}UpLeg"), (f"{side}UpLeg", f"{side}Leg"), (f"{side}Leg", f"{side}Foot"),
        ]
    return pairs


#: Adjacent segment pairs (excluded from self-contact), as label index pairs (a < b).
ADJACENT: frozenset[tuple[int, int]] = frozenset(
    tuple(sorted((INDEX[a], INDEX[b]))) for a, b in _chain_pairs()
)


def adjacency_matrix() -> np.ndarray:
    """(19, 19) bool: True for a segment with itself and for adjacent pairs."""
    A = np.eye(len(SEGMENTS), dtype=bool)
    for a, b in ADJACENT:
        A[a, b] = A[b, a] = True
    return A


@dataclass(frozen=True)
class SegmentCost:
    """Stage II settings of one segment: how many points to select and their quadratic costs."""

    sample_points: int
    point_cost: float
    normal_cost: float


def _costs() -> dict[str, SegmentCost]:
    table = {
        "torso": SegmentCost(50, 20.0, 5.0),
        "hips": SegmentCost(40, 20.0, 0.0),
        "head": SegmentCost(20, 1.0, 1.0),
    }
    per_side = {
        "Shoulder": SegmentCost(30, 0.0, 0.5),
        "UpperArm": SegmentCost(30, 0.0, 0.1),
        "Arm": SegmentCost(15, 10.0, 5.0),
        "ForeArm": SegmentCost(8, 10.0, 5.0),
        "Hand": SegmentCost(15, 10.0, 1.0),
        "UpLeg": SegmentCost(25, 10.0, 5.0),
        "Leg": SegmentCost(20, 10.0, 5.0),
        "Foot": SegmentCost(30, 10.0, 1.0),
    }
    for side in ("left", "right"):
        for part, cost in per_side.items():
            table[side + part] = cost
    return table


#: Reference per-segment costs (sum of sample_points = 456).
DEFAULT_COSTS: dict[str, SegmentCost] = _costs()


def labels_from_skinning(weights: np.ndarray, bone_segments: list[str], template: np.ndarray,
                         upper_arm_split: float = UPPER_ARM_SPLIT) -> np.ndarray:
    """Per-vertex segment labels from a body model's own skinning weights.

    Each vertex takes the segment of its strongest bone.  Bones of the upper arm are given as
    ``"leftArm"`` / ``"rightArm"``; their vertices are then split by lateral distance in the T-pose:
    with ``r = (|y| - min|y|) / (max|y| - min|y|)`` inside the segment (world frame, y = left),
    ``r <= upper_arm_split`` becomes ``"leftUpperArm"`` / ``"rightUpperArm"`` (proximal part).

    Args:
        weights: (V, B) float skinning weights (rows need not be normalised; dense or scipy sparse).
        bone_segments: (B,) segment name of every bone (a name of :data:`SEGMENTS`).
        template: (V, 3) float T-pose vertices, metres, world frame (y = body left).
        upper_arm_split: proximal share of the upper arm.

    Returns:
        (V,) int64 labels into :data:`SEGMENTS`.
    """
    unknown = sorted({s for s in bone_segments if s not in INDEX})
    if unknown:
        raise ValueError(f"unknown segment names {unknown}; expected names of umr_pin.sources.segments.SEGMENTS")
    bone_label = np.array([INDEX[s] for s in bone_segments], dtype=np.int64)
    if hasattr(weights, "toarray"):
        strongest = np.asarray(weights.argmax(axis=1)).reshape(-1)
    else:
        strongest = np.asarray(weights).argmax(axis=1)
    labels = bone_label[strongest]
    template = np.asarray(template, dtype=float)
    for side in ("left", "right"):
        arm = labels == INDEX[f"{side}Arm"]
        if not arm.any():
            continue
        lateral = np.abs(template[arm, 1])
        span = lateral.max() - lateral.min()
        ratio = (lateral - lateral.min()) / span if span > 0 else np.zeros_like(lateral)
        idx = np.flatnonzero(arm)
        labels[idx[ratio <= upper_arm_split]] = INDEX[f"{side}UpperArm"]
    return labels
