"""The documented import path of :mod:`bilateral.analysis.stability` (the README's examples use it)."""

from bilateral.analysis.stability import *  # noqa: F403
from bilateral.analysis.stability import __all__  # noqa: F401
