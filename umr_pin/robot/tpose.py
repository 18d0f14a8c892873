"""T-pose of a robot: registry joint values, placed standing on the floor facing +x.

The automatic T-pose (limb chains found from the kinematic tree, solved with placo) replaces
:func:`tpose_configuration` when it lands; until then joints the registry does not name stay at 0.
"""

from __future__ import annotations

import numpy as np


def tpose_configuration(robot) -> np.ndarray:
    """(nq,) T-pose of ``robot`` standing on z = 0, facing +x."""
    q = robot.clip_joints(robot.configuration(robot.spec.tpose))
    return robot.set_root_on_floor(q)
