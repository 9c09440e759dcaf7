"""stereo2view: signed-disparity estimation and novel-view synthesis for stereo 3D content."""

import logging

from .types import Disparity, DisparityRange, StereoPair, View

__version__ = "0.1.0"
__all__ = ["Disparity", "DisparityRange", "StereoPair", "View", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
