"""Stage II building blocks on Pinocchio / ProxSuite / coal.

Bound points (:mod:`.points`), residual blocks (:mod:`.tracking`, :mod:`.ground`,
:mod:`.self_contact`, :mod:`.smoothness`; shared protocol in :mod:`.blocks`), constraint blocks
(:mod:`.constraints`, collision geometry in :mod:`.collision`), the step QP (:mod:`.qp`), one frame's
Gauss-Newton iterations (:mod:`.step`), the trajectory filter (:mod:`.filter`) and the bidirectional
DP (:mod:`.dp`).  Conventions: Pinocchio free-flyer q (root quaternion x, y, z, w), Jacobians with
respect to the tangent of ``pin.integrate``, every residual row scaled by sqrt(cost).
"""

from umr_pin.retarget.blocks import ResidualBlock, stack_residuals
from umr_pin.retarget.collision import Distances, floor_distances, self_distances
from umr_pin.retarget.constraints import (
                                        ConstraintRows,
                                        FloorCollision,
                                        FloorPoints,
                                        JointLimits,
                                        SelfCollision,
)
from umr_pin.retarget.dp import (
                                        DPResult,
                                        DPSettings,
                                        merge_bidirectional,
                                        select_trajectory,
)
from umr_pin.retarget.filter import (
                                        FilterSettings,
                                        filter_trajectory,
                                        smooth_columns,
                                        smooth_rotations,
)
from umr_pin.retarget.ground import AnchorTracker, GroundAnchors, GroundContact
from umr_pin.retarget.points import BoundPoints, PointKinematics
from umr_pin.retarget.qp import (
                                        FLAG_FALLBACK,
                                        FLAG_RELAXED,
                                        FLAG_TRUST_REGION,
                                        QPSettings,
                                        StepQP,
                                        StepResult,
)
from umr_pin.retarget.self_contact import SelfContactPairs
from umr_pin.retarget.smoothness import (
                                        AccelerationSmoothness,
                                        VelocitySmoothness,
                                        dof_weights,
)
from umr_pin.retarget.step import FrameResult, FrameSolver, SolverSettings
from umr_pin.retarget.tracking import NormalTracking, PointTracking

__all__ = [
                                        "FLAG_FALLBACK",
                                        "FLAG_RELAXED",
                                        "FLAG_TRUST_REGION",
                                        "AccelerationSmoothness",
                                        "AnchorTracker",
                                        "BoundPoints",
                                        "ConstraintRows",
                                        "DPResult",
                                        "DPSettings",
                                        "Distances",
                                        "FilterSettings",
                                        "FloorCollision",
                                        "FloorPoints",
                                        "FrameResult",
                                        "FrameSolver",
                                        "GroundAnchors",
                                        "GroundContact",
                                        "JointLimits",
                                        "NormalTracking",
                                        "PointKinematics",
                                        "PointTracking",
                                        "QPSettings",
                                        "ResidualBlock",
                                        "SelfCollision",
                                        "SelfContactPairs",
                                        "SolverSettings",
                                        "StepQP",
                                        "StepResult",
                                        "VelocitySmoothness",
                                        "dof_weights",
                                        "filter_trajectory",
                                        "floor_distances",
                                        "merge_bidirectional",
                                        "select_trajectory",
                                        "self_distances",
                                        "smooth_columns",
                                        "smooth_rotations",
                                        "stack_residuals",
]
