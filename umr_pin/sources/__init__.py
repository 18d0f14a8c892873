"""Human motion sources: every adapter produces a :class:`SurfaceMotion`."""

from umr_pin.sources.motion import SurfaceMotion
from umr_pin.sources import segments

__all__ = ["SurfaceMotion", "segments"]
