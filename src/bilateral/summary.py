"""The documented import path of :mod:`bilateral.analysis.summary` (the README's examples use it)."""

from bilateral.analysis.summary import *  # noqa: F403
from bilateral.analysis.summary import __all__  # noqa: F401
