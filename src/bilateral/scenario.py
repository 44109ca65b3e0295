"""The documented import path of :mod:`bilateral.config.scenario` (the README's examples use it)."""

from bilateral.config.scenario import *  # noqa: F403
from bilateral.config.scenario import __all__  # noqa: F401
