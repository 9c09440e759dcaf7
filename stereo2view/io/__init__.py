"""Input/output: stereo layouts, still images and frame folders, video, disparity EXR.

Modules (imported on demand, so ``import stereo2view.io.layouts`` does not load PyAV/OIIO):

* :mod:`~stereo2view.io.layouts`: ``Layout``, ``split_packed``, ``pack_pair``, ``quilt``,
  ``default_quilt_grid``, ``detect_layout``.
* :mod:`~stereo2view.io.frames`: ``read_image``, ``write_image``, ``find_frames``/``FrameSet`` (OIIO).
* :mod:`~stereo2view.io.video`: ``VideoReader``; :mod:`~stereo2view.io.video_writer`: ``VideoWriter`` (PyAV).
* :mod:`~stereo2view.io.exr`: ``write_disparity_exr``, ``read_exr``, ``depth_from_disparity``.
* :mod:`~stereo2view.io.source`: ``open_stereo_source`` -> ``StereoSource`` of ``StereoPair``.
"""

#: What a video reader does with a frame it cannot decode (``--on-bad-frame``): ``stop`` with an
#: ``InputError`` naming the frame, or ``repeat`` the previous good frame in its place (see
#: :class:`stereo2view.io.video.VideoReader`). Here, free of PyAV, so that the config can use it.
BAD_FRAME_POLICIES = ("stop", "repeat")

#: libx264's speed presets (``--encoder-preset``), fastest first, and the top of its ``--crf``
#: scale (8-bit); here, free of PyAV, for the config.
X264_PRESETS = (
    "ultrafast",
    "superfast",
    "veryfast",
    "faster",
    "fast",
    "medium",
    "slow",
    "slower",
    "veryslow",
)
MAX_CRF = 51
