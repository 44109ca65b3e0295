"""bilateral: bilateral teleoperation under time-varying delay and actuator saturation.

Everything that runs per time step is the compiled core (``bilateral._core``, C++17, built when
the package is installed); what the package caches on disk, and how to move it, is said in
:mod:`bilateral.cache` (``BILATERAL_CACHE_DIR``).
"""

from __future__ import annotations

__version__ = "0.1.0"
