"""Compatibility path: ``rps3_mj.render`` is now split by job into :mod:`rps3_mj.outputs.video`
(the request and the video), :mod:`~rps3_mj.outputs.episodes` (what is shown),
:mod:`~rps3_mj.outputs.renderer` (frames), :mod:`~rps3_mj.outputs.encoder` (ffmpeg),
:mod:`~rps3_mj.outputs.gl_backend` (OpenGL) and :mod:`rps3_mj.cli.render` (the command-line
options). Every public name of the old module keeps importing from here; new code imports from
the new paths.
"""

from rps3_mj.cli.argtypes import size_arg
from rps3_mj.cli.render import add_render_arguments, render_from_args, render_options_from_args
from rps3_mj.outputs.encoder import FrameEncoder
from rps3_mj.outputs.episodes import DEFAULT_FPS, Episode, frame_times
from rps3_mj.outputs.gl_backend import GLBackendError, configure_gl, gl_backend, max_frame_size
from rps3_mj.outputs.progress import progress_printer
from rps3_mj.outputs.renderer import (
    DEFAULT_CAMERA,
    DEFAULT_SIZE,
    GHOST_BODY,
    GHOST_INFLATE,
    LEG_GEOMS,
    FrameRenderer,
    Quality,
    drop_unused_gl_resources,
    force_colors,
    ghost_scale,
    overlay_texts,
    parse_size,
    scene_cameras,
)
from rps3_mj.outputs.video import (
    DEFAULT_MAX_FRAMES,
    VIDEO_SUFFIXES,
    RenderStats,
    check_video_request,
    render_result,
    render_video,
)

__all__ = [
    "DEFAULT_CAMERA",
    "DEFAULT_FPS",
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_SIZE",
    "GHOST_BODY",
    "GHOST_INFLATE",
    "LEG_GEOMS",
    "VIDEO_SUFFIXES",
    "Episode",
    "FrameEncoder",
    "FrameRenderer",
    "GLBackendError",
    "Quality",
    "RenderStats",
    "add_render_arguments",
    "check_video_request",
    "configure_gl",
    "drop_unused_gl_resources",
    "force_colors",
    "frame_times",
    "ghost_scale",
    "gl_backend",
    "max_frame_size",
    "overlay_texts",
    "parse_size",
    "progress_printer",
    "render_from_args",
    "render_options_from_args",
    "render_result",
    "render_video",
    "scene_cameras",
    "size_arg",
]
