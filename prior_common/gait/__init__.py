"""Reference gait priors (paper §III-B): motion loaders, preprocessing, template library, GaitGenerator."""

from prior_common.gait.build import build_library
from prior_common.gait.config import SHIPPED_LIBRARY, SHIPPED_SOURCE, GaitConfig
from prior_common.gait.generator import GaitGenerator
from prior_common.gait.loaders import MotionClip, UnsafePickleError, load_motion, load_schwartz, restricted_loads
from prior_common.gait.templates import GaitLibrary, GaitTemplate

__all__ = [
    "SHIPPED_LIBRARY", "SHIPPED_SOURCE", "GaitConfig", "GaitGenerator", "GaitLibrary", "GaitTemplate",
    "MotionClip", "UnsafePickleError", "build_library", "load_motion", "load_schwartz", "restricted_loads",
]
