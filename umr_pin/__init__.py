"""umr-pin: Unified Motion Retargeting for any URDF/MJCF humanoid on Pinocchio.

Data flows one way::

    sources/ -> SurfaceMotion -> correspondence/ -> retarget/ -> RetargetResult
                                                      -> io/ (export), evaluate/, viz/

Conventions (frames, quaternion order, units) live in :mod:`umr_pin.conventions`.
"""

__version__ = "0.1.0"
