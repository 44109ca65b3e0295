"""bilateral: bilateral teleoperation under time-varying delay and actuator saturation.

The compiled code is cached on disk; where, and how to move it, is said in
:mod:`bilateral.jit` (``BILATERAL_CACHE_DIR``).
"""

from __future__ import annotations

__version__ = "0.1.0"
