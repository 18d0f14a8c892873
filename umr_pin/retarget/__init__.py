"""Stage II on Pinocchio / ProxSuite / coal: ``Retargeter(robot, correspondence, settings).run(motion)``.

End to end (:mod:`.retargeter`): settings (:mod:`.settings`), per-frame targets (:mod:`.targets`),
the selected set I (:mod:`.selection`) and the contact maps (:mod:`.contacts`) feed the blocks below.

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
from umr_pin.retarget.contacts import GroundMap, SelfContactMap, SelfContactMapper, ground_map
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
from umr_pin.retarget.retargeter import Retargeter
from umr_pin.retarget.selection import Selection, select_points
from umr_pin.retarget.self_contact import SelfContactPairs
from umr_pin.retarget.settings import RetargetSettings
from umr_pin.retarget.smoothness import (
                                        AccelerationSmoothness,
                                        VelocitySmoothness,
                                        dof_weights,
)
from umr_pin.retarget.step import FrameResult, FrameSolver, SolverSettings
from umr_pin.retarget.targets import FrameTargets, TargetMap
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
                                        "FrameTargets",
                                        "GroundAnchors",
                                        "GroundContact",
                                        "GroundMap",
                                        "JointLimits",
                                        "NormalTracking",
                                        "PointKinematics",
                                        "PointTracking",
                                        "QPSettings",
                                        "ResidualBlock",
                                        "RetargetSettings",
                                        "Retargeter",
                                        "Selection",
                                        "SelfCollision",
                                        "SelfContactMap",
                                        "SelfContactMapper",
                                        "SelfContactPairs",
                                        "SolverSettings",
                                        "StepQP",
                                        "StepResult",
                                        "TargetMap",
                                        "VelocitySmoothness",
                                        "dof_weights",
                                        "filter_trajectory",
                                        "floor_distances",
                                        "ground_map",
                                        "merge_bidirectional",
                                        "select_points",
                                        "select_trajectory",
                                        "self_distances",
                                        "smooth_columns",
                                        "smooth_rotations",
                                        "stack_residuals",
]
