"""Offscreen MuJoCo videos (H.264 mp4) of rps3 simulations: the request, checked; the frames,
rendered and encoded.

A video is one simulation, or several side by side (one panel each, e.g. SMC and FL of one
scenario). Frame k shows simulation time ``t0 + k / (fps * slowmo)``; each frame's pose is
interpolated from the samples, projected onto the constraint manifold with
:func:`rps3_mj.model.kinematics.full_pose`, checked (:meth:`FrameRenderer.check_poses`) for
every frame before the first is drawn, rendered by :class:`rps3_mj.outputs.renderer.FrameRenderer`
and streamed to ffmpeg by :class:`rps3_mj.outputs.encoder.FrameEncoder`. Playback is real time
by default: video second = simulation second x ``slowmo``.

The jobs live in modules of their own: :mod:`~rps3_mj.outputs.gl_backend` (the OpenGL backend),
:mod:`~rps3_mj.outputs.episodes` (what is shown, frame times), :mod:`~rps3_mj.outputs.renderer`
(frames), :mod:`~rps3_mj.outputs.encoder` (ffmpeg). Importing this module imports no mujoco and
chooses no backend. This module never prints; progress is reported through a callback.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter
from typing import Any

import numpy as np

from rps3_mj.files import atomic_path
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params
from rps3_mj.outputs.encoder import FrameEncoder
from rps3_mj.outputs.episodes import DEFAULT_FPS, Episode, frame_times, interpolate
from rps3_mj.outputs.gl_backend import check_gl_frame_size
from rps3_mj.outputs.renderer import (
    DEFAULT_CAMERA,
    DEFAULT_SIZE,
    FrameRenderer,
    Quality,
    overlay_min_width,
    overlay_texts,
    parse_size,
    scene_cameras,
)

__all__ = [
    "DEFAULT_MAX_FRAMES",
    "FFMPEG_MAX_PIXELS",
    "MEMORY_PER_PIXEL",
    "MIN_FPS",
    "VIDEO_SUFFIXES",
    "RenderStats",
    "check_frame_size",
    "check_video_request",
    "check_video_suffix",
    "frame_count",
    "memory_needed",
    "overlay_problem",
    "render_result",
    "render_video",
]

#: Default limit on the number of frames of one video (``--max-frames``): 100 000 frames are
#: 55 min of video at 30 fps and about an hour of rendering on 2 CPU cores.
DEFAULT_MAX_FRAMES: int = 100_000
#: File suffixes of containers that hold H.264 (what ``--out`` of a video may end in).
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".m4v", ".mov", ".mkv")
#: Lowest frame rate (frames/s): imageio-ffmpeg passes the rate as a fraction with a
#: denominator of at most 1e6 (``Fraction.limit_denominator``), so 1e-9 became ``-r 0`` and a
#: broken pipe; at 1e-3 the fraction is exact to 0.1 %.
MIN_FPS: float = 1e-3
#: ffmpeg refuses a frame of ``(w + 128) * (h + 128) >= INT_MAX / 8`` pixels
#: (``av_image_check_size``: 16384 x 16384 fails although OpenGL can render it).
FFMPEG_MAX_PIXELS: int = (2**31 - 1) // 8
#: Bytes of memory per pixel of a frame while rendering: 5 RGB frames of this process (3 frame
#: buffers travelling to ffmpeg, the read buffer and the flipped frame) and about 20 frames of
#: libx264's look-ahead in YUV 4:2:0 (1.5 bytes per pixel) at the ``veryfast`` preset.
MEMORY_PER_PIXEL: float = 5 * 3 + 20 * 1.5


@dataclass(frozen=True)
class RenderStats:
    """What :func:`render_video` did and how long each stage took.

    Attributes:
        path: the mp4 written.
        frames: number of frames.
        fps: frames per video second.
        size: (width, height) in pixels.
        backend: OpenGL backend used (``"egl"``, ``"osmesa"``...).
        seconds: wall time (s) per stage: ``state`` (interpolation, set_state, scene update),
            ``render`` (mjr_render + readPixels), ``overlay`` (text and colour bar commands),
            ``encode`` (handing frames to ffmpeg; blocks when ffmpeg falls behind), ``total``.
    """

    path: Path
    frames: int
    fps: float
    size: tuple[int, int]
    backend: str
    seconds: dict[str, float] = field(default_factory=dict)

    def ms_per_frame(self) -> dict[str, float]:
        """Milliseconds per frame of each stage of :attr:`seconds`."""
        return {k: 1e3 * v / max(self.frames, 1) for k, v in self.seconds.items()}


def check_video_suffix(out: str | os.PathLike[str]) -> None:
    """Raise ``ValueError`` unless ``out`` ends in one of :data:`VIDEO_SUFFIXES`."""
    suffix = Path(out).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(
            f"video file {os.fspath(out)!r} must end in "
            f"{' or '.join(VIDEO_SUFFIXES)} (H.264 containers), got "
            f"{suffix or 'no suffix'!r}"
        )


def frame_count(duration: float, fps: float, slowmo: float, max_frames: int | None = None) -> int:
    """Frames of a video of ``duration`` simulated seconds (``duration * fps * slowmo + 1``).

    Raises:
        ValueError: with the numbers: ``fps`` below :data:`MIN_FPS`, more than ``max_frames``
            frames (``None``: no limit), or a run of nonzero duration in a single frame (it
            would show only the first sample).
    """
    frame_times(0.0, 0.0, fps, slowmo)  # checks fps and slowmo
    if fps < MIN_FPS:
        raise ValueError(
            f"fps must be at least {MIN_FPS:g} frames/s (ffmpeg's frame rate is a fraction "
            f"with a denominator of at most 1e6), got {fps:g}"
        )
    frames = int(np.floor(float(duration) * fps * slowmo + 1e-9)) + 1
    if frames < 2 and duration > 0:
        raise ValueError(
            f"the video would show {duration:g} s of simulation in 1 frame (a frame every "
            f"{1 / (fps * slowmo):.3g} s of simulation at {fps:g} fps x slowmo {slowmo:g}): "
            f"raise --fps or --slowmo"
        )
    if max_frames is not None and frames > max_frames:
        raise ValueError(
            f"the video would have {frames:,} frames ({duration:g} s x {fps:g} fps "
            f"x slowmo {slowmo:g}); the limit is {max_frames:,} "
            f"(--max-frames N to raise it)"
        )
    return frames


def check_video_request(
    *,
    duration: float,
    panels: int = 1,
    fps: float = DEFAULT_FPS,
    size: str | Sequence[int] = DEFAULT_SIZE,
    camera: str = DEFAULT_CAMERA,
    slowmo: float = 1.0,
    out: str | os.PathLike[str] | None = None,
    max_frames: int | None = DEFAULT_MAX_FRAMES,
    model: Any = None,
) -> int:
    """Check a video request before any work is done; returns the number of frames.

    Checks the frame rate and slow motion, the size (even, at least 16 px per panel, within
    what ffmpeg encodes and :func:`~rps3_mj.outputs.gl_backend.max_frame_size` of this
    OpenGL), the camera (a camera of the scene), the file suffix (:data:`VIDEO_SUFFIXES`) and
    the frame count (:func:`frame_count`, at most ``max_frames``; ``None``: no limit).

    Args:
        duration: simulated time span to show (s).

    Raises:
        ValueError: what is wrong, with the numbers (e.g. the frames a request needs).
        GLBackendError: no OpenGL context can be created.
    """
    width, height = parse_size(size)
    if out is not None:
        check_video_suffix(out)
    frames = frame_count(duration, fps, slowmo, max_frames)
    if width // panels < 16:
        raise ValueError(f"width {width} is too small for {panels} panels (16 px each)")
    cams = scene_cameras(model)
    if camera not in cams:
        raise ValueError(f"camera {camera!r} not in the scene; cameras: {', '.join(cams)}")
    check_gl_frame_size(width, height)  # what this OpenGL allocates
    check_frame_size(width, height, panels)  # what ffmpeg encodes
    return frames


def overlay_problem(width: int, height: int, panels: int) -> str | None:
    """Why the overlay of ``panels`` panels in a ``width`` x ``height`` video would run into
    the next panel (:func:`overlay_min_width`), with the size that holds it; None if it fits."""
    need = overlay_min_width(height)
    if width // panels >= need:
        return None
    return (
        f"panels of {width // panels} px are narrower than the {need} px the overlay needs at "
        f"{height} px height (--size {_even(need * panels)}x{height} or wider shows it)"
    )


def check_frame_size(width: int, height: int, panels: int) -> None:
    """Raise ``ValueError`` unless a ``width`` x ``height`` frame of ``panels`` panels has
    16 px per panel and is encodable (:data:`FFMPEG_MAX_PIXELS`)."""
    if width // panels < 16:
        raise ValueError(f"width {width} is too small for {panels} panels (16 px each)")
    if (width + 128) * (height + 128) >= FFMPEG_MAX_PIXELS:
        raise ValueError(
            f"size {width}x{height} is larger than ffmpeg encodes ((width + 128) x (height + "
            f"128) must stay below {FFMPEG_MAX_PIXELS:,} pixels)"
        )


def _even(n: int) -> int:
    return n + (n % 2)


def memory_needed(size: Sequence[int]) -> float:
    """Bytes of memory rendering a video of ``size`` (width, height) takes (estimate,
    :data:`MEMORY_PER_PIXEL`), beside the loaded results."""
    width, height = parse_size(size)
    return MEMORY_PER_PIXEL * width * height


def render_video(
    episodes: Episode | Sequence[Episode],
    out: str | os.PathLike[str],
    *,
    fps: float = DEFAULT_FPS,
    size: str | Sequence[int] = DEFAULT_SIZE,
    camera: str = DEFAULT_CAMERA,
    slowmo: float = 1.0,
    model: Any = None,
    f_max: float | None = None,
    overlay: bool = True,
    quality: Quality | str = Quality.FAST,
    crf: int = 23,
    preset: str = "veryfast",
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = True,
    max_frames: int | None = None,
) -> RenderStats:
    """Render one simulation, or several side by side, into an H.264 mp4.

    Frames are streamed to ffmpeg as they are rendered. Frame k shows simulation time
    ``t0 + k / (fps * slowmo)`` (see :func:`frame_times`); samples are linearly interpolated
    (poses re-projected on the constraint manifold with :func:`kinematics.full_pose`); a
    simulation shorter than the longest holds its last sample.

    Args:
        episodes: one :class:`Episode` or a sequence of them (one panel each, left to right).
        out: the video path, ending in one of :data:`VIDEO_SUFFIXES` (``.mp4``...); parent
            folders are created. Written to a temporary name in the same folder (created, and
            so checked writable, before the first frame) and renamed when complete: a failed
            or interrupted render leaves no file under ``out`` and an existing ``out`` untouched.
        fps: frames per video second.
        size: (width, height) or ``"WxH"`` of the whole video (pixels, even).
        camera: camera of the scene (``"iso"``, ``"side"``, ``"track"``).
        slowmo: slow-motion factor (2 = half speed); 1 = real time.
        model: the scene; default ``models/scene_massless.xml`` via :func:`rps3_mj.mj.loader.load`.
        f_max: force (N) at the ends of the colormap; default the largest ``|F|`` of all episodes.
        overlay: draw the text overlay and the colour bar (in panels narrower than
            :func:`overlay_min_width` its text runs into the next panel: see
            :func:`overlay_problem`).
        quality: :class:`Quality`, ``"fast"`` (default) or ``"full"``.
        crf, preset: libx264 quality (lower crf = better, 23 = ffmpeg's default) and speed.
        progress: called as ``progress(frames_done, frames_total)`` after every frame.
        overwrite: replace an existing ``out`` (default); ``False`` raises
            ``FileExistsError``.
        max_frames: refuse (``ValueError``) a video of more frames; ``None``: no limit.

    Returns:
        :class:`RenderStats` with the path, frame count and time per stage.

    Raises:
        ValueError: bad arguments (size, fps, camera, episode arrays), or a frame's pose that
            cannot be posed (checked for every frame before the first is drawn).
        OSError: the folder of ``out`` is not writable (before the first frame).
        GLBackendError: no OpenGL context (the message says what to install).
    """
    eps = [episodes] if isinstance(episodes, Episode) else list(episodes)
    if not eps:
        raise ValueError("episodes must hold at least one Episode, got none")
    width, height = parse_size(size)
    check_frame_size(width, height, len(eps))
    check_video_suffix(out)
    t_lo, t_hi = min(float(e.t[0]) for e in eps), max(float(e.t[-1]) for e in eps)
    if max_frames is not None:
        frame_count(t_hi - t_lo, fps, slowmo, max_frames)
    t_frames = frame_times(t_lo, t_hi, fps, slowmo)
    if f_max is None:
        finite = [np.abs(e.F[np.isfinite(e.F)]) for e in eps]
        f_max = max([float(f.max()) for f in finite if f.size] + [0.0]) or 1.0
    path = Path(out)
    seconds = {"encode": 0.0}
    t_start = perf_counter()
    with atomic_path(path, overwrite=overwrite) as tmp:  # refuses an existing out first
        _check_writable(tmp, path)
        # ffmpeg starts on its own thread while the OpenGL context is made, and is fed from it:
        # rendering frame k+1 overlaps writing frame k into ffmpeg's pipe
        encoder = None
        try:
            encoder = FrameEncoder(tmp, (width, height), fps=float(fps), crf=crf, preset=preset)
            with FrameRenderer(
                model,
                width=width,
                height=height,
                panels=len(eps),
                camera=camera,
                f_max=f_max,
                overlay=overlay,
                quality=quality,
            ) as fr:
                _render_frames(fr, encoder, eps, t_frames, seconds, progress)
                backend = fr.backend
        except BaseException:
            if encoder is not None:  # stop ffmpeg without waiting for a file nobody keeps
                encoder.abort()
            raise
    seconds["total"] = perf_counter() - t_start
    n = int(t_frames.shape[0])
    return RenderStats(
        path=path, frames=n, fps=float(fps), size=(width, height), backend=backend, seconds=seconds
    )


def _check_writable(tmp: Path, path: Path) -> None:
    """Create the (empty) temporary file ffmpeg will write: a folder that takes no file fails
    here, with one line, instead of in ffmpeg's pipe after the first frame."""
    try:
        with open(tmp, "wb"):
            pass
    except OSError as err:
        raise OSError(
            f"cannot write the video {path}: no file can be created in {path.parent} "
            f"({err.strerror})"
        ) from None


def _render_frames(
    fr: FrameRenderer,
    encoder: FrameEncoder,
    eps: list[Episode],
    t_frames: np.ndarray,
    seconds: dict[str, float],
    progress: Callable[[int, int], None] | None,
) -> None:
    """Pose, draw and encode every frame (poses checked for all frames first)."""
    t0 = perf_counter()
    frames = []
    for ep in eps:
        x = interpolate(t_frames, ep.t, ep.q[:, list(kin.X_INDEX)])
        x_ref = interpolate(t_frames, ep.t, ep.q_ref[:, list(kin.X_INDEX)])
        # the reference's dependent coordinates come from the same closed form
        q = kin.full_pose(x, fr.params)
        fr.check_poses(q, t_frames)
        frames.append(
            (
                q,
                kin.full_pose(x_ref, fr.params),
                interpolate(t_frames, ep.t, ep.F),
                interpolate(t_frames, ep.t, np.asarray(ep.error)),  # set by Episode
            )
        )
    fr.seconds["state"] += perf_counter() - t0

    def pose(k: int) -> list[tuple[str, str, str, str]]:
        texts = []
        for i, (ep, (q, q_ref, F, e)) in enumerate(zip(eps, frames, strict=True)):
            fr.set_state(i, q[k], q_ref[k], F[k])
            texts.append(overlay_texts(ep, float(t_frames[k]), F[k], e[k]))
        return texts

    n = t_frames.shape[0]
    texts = pose(0)
    for k in range(n):
        fr.draw(texts)
        if k + 1 < n:  # the CPU work of the next frame while OpenGL rasterizes
            texts = pose(k + 1)
        t1 = perf_counter()
        buf = encoder.buffer()  # blocks only when ffmpeg falls behind
        seconds["encode"] += perf_counter() - t1
        encoder.put(fr.read(buf))
        if progress is not None:
            progress(k + 1, n)
    t1 = perf_counter()
    encoder.finish()  # waits for ffmpeg to finish the file
    seconds["encode"] += perf_counter() - t1
    seconds.update(fr.seconds)


def render_result(
    results: Any | Sequence[Any],
    out: str | os.PathLike[str],
    *,
    params: Params | None = None,
    **kwargs: Any,
) -> RenderStats:
    """Render saved or in-memory results (one, or several side by side) into an mp4.

    Args:
        results: a ``Result``, a ``.npz`` path, or a sequence of them (panels left to right).
        out: the .mp4 path.
        params: parameters for the full poses (default :class:`Params`, the scene's geometry).
        **kwargs: keyword options of :func:`render_video` (fps, size, camera, slowmo, ...).
    """
    from rps3_mj.sim.results import Result  # a lower layer; imported when needed

    items = results if isinstance(results, (list, tuple)) else [results]
    eps = []
    for item in items:
        if isinstance(item, (str, os.PathLike)):
            item = Result.load(item)
        eps.append(item if isinstance(item, Episode) else Episode.from_result(item, params))
    return render_video(eps, out, **kwargs)
