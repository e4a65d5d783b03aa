"""``rps3 render``: saved result(s) -> an H.264 video (offscreen MuJoCo rendering), and the
video options it shares with ``rps3 simulate --video``.

Every input is checked before a frame is rendered: ``--out`` (a video suffix, not an existing
file unless ``--overwrite``, a folder that takes a file), each result file (a readable rps3
``.npz`` whose every sample can be shown; the message names the file, the field and the first
bad sample), the frame rate, size, camera and frame count
(:func:`rps3_mj.outputs.video.check_video_request`) and the OpenGL backend. Missing folders of
``--out`` are created, as ``rps3 simulate --out`` creates its folder, and the final line says
so. A run that diverged is rendered up to its divergence, and the overlay and the final line say
when and why. The video is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rps3_mj.cli.argtypes import (
    add_overwrite_argument,
    add_progress_argument,
    positive_number,
    size_arg,
    whole_number,
)
from rps3_mj.cli.session import Session, format_bytes, memory_limit
from rps3_mj.outputs.episodes import DEFAULT_FPS
from rps3_mj.outputs.renderer import DEFAULT_CAMERA, DEFAULT_SIZE, Quality
from rps3_mj.outputs.video import DEFAULT_MAX_FRAMES

__all__ = [
    "MAX_PANELS",
    "add_render",
    "add_render_arguments",
    "check_output_folder",
    "fit_overlay",
    "render_from_args",
    "render_options_from_args",
    "run_render",
]


#: The most results (controllers) one video shows side by side (``rps3 render``,
#: ``rps3 simulate --video``): four panels of 320 px in the default 1280 px width.
MAX_PANELS = 4


def check_output_folder(out: Path) -> list[Path]:
    """Check that a file can be written where ``out`` goes, before any work; returns the missing
    folders (outermost first) that writing it will create.

    Raises:
        NotADirectoryError: a parent of ``out`` exists and is not a folder.
        OSError: (PermissionError among them) no file can be created in the nearest existing folder (a
            read-only folder, ``/proc``, a full disk...).
    """
    folder = out.parent if str(out.parent) else Path(".")
    missing = []
    while not folder.exists():
        missing.append(folder)
        if folder.parent == folder:
            break
        folder = folder.parent
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"--out {out}: {folder} exists and is not a folder")
    try:
        with tempfile.TemporaryFile(dir=folder, prefix=".rps3-write-check-"):
            pass
    except OSError as err:
        raise OSError(
            f"--out {out}: no file can be created in {folder} ({err.strerror or err})"
        ) from None
    return missing[::-1]


def _load_episodes(sources: list[Path]) -> list[Any]:
    """The episodes of the result files; a bad file is one line naming it."""
    from rps3_mj.outputs.episodes import Episode
    from rps3_mj.sim.results import Result

    eps = []
    for src in sources:
        result = Result.load(src)  # its errors name the file
        try:
            eps.append(Episode.from_result(result))
        except ValueError as err:
            raise ValueError(f"{src}: {err}") from None
    return eps


def run_render(args: argparse.Namespace) -> int:
    """Do ``rps3 render``; returns the exit code (errors raise, see :func:`rps3_mj.cli.main`)."""
    from rps3_mj.outputs import video
    from rps3_mj.outputs.progress import progress_printer

    session = Session.of(args, "render")
    out = Path(args.out)
    opts = render_options_from_args(args)
    session.activity = "checking the inputs"
    sources = [Path(p) for p in args.results]
    if len(sources) > MAX_PANELS:
        raise ValueError(
            f"rps3 render shows at most {MAX_PANELS} results side by side, got {len(sources)}"
        )
    for src in sources:
        if src.resolve() == out.resolve():
            raise ValueError(f"--out {out} is one of the results to render")
    video.check_video_suffix(out)
    session.outputs.check([out])
    created = check_output_folder(out)
    request = {k: opts[k] for k in ("fps", "size", "camera", "slowmo")}
    video.check_video_request(duration=0.0, panels=len(sources), max_frames=None, **request)
    need, limit = video.memory_needed(opts["size"]), memory_limit(None)
    if need > limit:
        w, h = opts["size"]
        raise ValueError(
            f"--size {w}x{h} needs about {format_bytes(need)} of memory to render; "
            f"{format_bytes(limit)} is available (3/4 of what is free): a smaller --size"
        )
    eps = _load_episodes(sources)
    span = max(float(e.t[-1]) for e in eps) - min(float(e.t[0]) for e in eps)
    video.check_video_request(
        duration=span, panels=len(eps), out=out, max_frames=opts["max_frames"], **request
    )
    notes = [f"created the folder {created[0]}"] if created else []
    notes += fit_overlay(opts, len(eps))
    show = sys.stderr.isatty() if args.progress is None else bool(args.progress)
    session.activity = f"rendering {out}"
    try:
        stats = video.render_video(
            eps,
            out,
            progress=progress_printer(sys.stderr) if show else None,
            overwrite=session.outputs.overwrite,
            **opts,
        )
    except BaseException:
        _remove_empty(created)
        raise
    session.outputs.record([stats.path])
    notes += [
        f"{src.name} {ep.divergence} (shown up to there)"
        for src, ep in zip(sources, eps, strict=True)
        if ep.divergence
    ]
    tail = "; " + "; ".join(notes) if notes else ""
    sys.stdout.write(f"wrote {stats.path} ({stats.frames} frames){tail}\n")
    return 0


def fit_overlay(opts: dict[str, Any], panels: int) -> list[str]:
    """Leave the overlay out of ``opts`` (render options) when its text would run into the
    next panel (:func:`rps3_mj.outputs.video.overlay_problem`); returns the note that says so
    (empty when the overlay fits or was not asked for)."""
    from rps3_mj.outputs.video import overlay_problem

    if not opts["overlay"]:
        return []
    w, h = opts["size"]
    problem = overlay_problem(w, h, panels)
    if problem is None:
        return []
    opts["overlay"] = False
    return [f"no overlay: {problem}"]


def _remove_empty(created: list[Path]) -> None:
    """Remove the folders this run created (innermost first) if they stayed empty."""
    for folder in reversed(created):
        try:
            folder.rmdir()
        except OSError:
            return


def add_render_arguments(parser: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """Add the ``rps3 render`` arguments to ``parser``.

    Args:
        parser: the (sub)command parser.
        positional: add the positional ``results`` (one .npz, or up to :data:`MAX_PANELS` side
            by side) and
            ``--out``; ``False`` adds only the video options (e.g. for ``rps3 simulate --video``).
    """
    if positional:
        parser.add_argument(
            "results",
            nargs="+",
            metavar="RESULT.npz",
            help="saved result(s); two to four render side by side",
        )
        parser.add_argument(
            "--out", "-o", required=True, metavar="VIDEO.mp4", help="the H.264 mp4 to write"
        )
    parser.add_argument(
        "--fps",
        type=positive_number("fps", "frames/s"),
        default=DEFAULT_FPS,
        help=f"video frame rate (default {DEFAULT_FPS:g})",
    )
    parser.add_argument(
        "--size",
        type=size_arg,
        default=DEFAULT_SIZE,
        metavar="WxH",
        help=f"video size in pixels, even numbers (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]})",
    )
    parser.add_argument(
        "--camera",
        default=DEFAULT_CAMERA,
        help=f"camera of models/scene.xml: iso, side or track (default {DEFAULT_CAMERA})",
    )
    parser.add_argument(
        "--slowmo",
        type=positive_number("slowmo", "(a factor)"),
        default=1.0,
        metavar="F",
        help="slow-motion factor, 2 = half speed (default 1, real time)",
    )
    parser.add_argument(
        "--force-range",
        type=positive_number("force range", "N"),
        default=None,
        metavar="N",
        help="leg force (N) at the ends of the colormap (default: largest |F|)",
    )
    parser.add_argument(
        "--quality",
        choices=[q.value for q in Quality],
        default="fast",
        help="fast (default: no shadows/reflections/textures) or full",
    )
    parser.add_argument("--no-overlay", action="store_true", help="no text overlay and colour bar")
    parser.add_argument(
        "--max-frames",
        type=whole_number,
        default=DEFAULT_MAX_FRAMES,
        metavar="N",
        help="refuse a video of more frames, checked before anything runs "
        f"(default {DEFAULT_MAX_FRAMES:,}: ~1 h of rendering)",
    )


def render_options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The :func:`rps3_mj.outputs.video.render_video` keyword options from arguments of
    :func:`add_render_arguments`."""
    return {
        "fps": args.fps,
        "size": args.size,
        "camera": args.camera,
        "slowmo": args.slowmo,
        "f_max": args.force_range,
        "overlay": not args.no_overlay,
        "quality": args.quality,
        "max_frames": getattr(args, "max_frames", DEFAULT_MAX_FRAMES),
    }


def render_from_args(
    args: argparse.Namespace, *, progress: Callable[[int, int], None] | None = None
) -> Path:
    """Render ``args.results`` into ``args.out`` from parsed arguments (no checks, no output
    but the video; ``rps3 render`` is :func:`run_render`); returns the mp4 path.

    Pass ``progress=progress_printer(sys.stderr)`` for a progress bar.
    """
    from rps3_mj.outputs.video import render_result

    stats = render_result(
        [Path(p) for p in args.results],
        args.out,
        progress=progress,
        **render_options_from_args(args),
    )
    return stats.path


def add_render(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 render``."""
    p = subparsers.add_parser(
        "render",
        help="render saved result(s) into an H.264 mp4 (offscreen)",
        description="Render one saved simulation result (.npz from rps3 simulate), or several "
        "side by side, into an mp4 with MuJoCo's offscreen renderer: the platform, "
        "a translucent ghost of the reference pose, legs coloured by force and an "
        "overlay with time, controller, scenario and tracking error. An existing "
        "--out is never replaced without --overwrite. OpenGL: MUJOCO_GL=egl|osmesa|glfw, "
        "or unset (EGL, then OSMesa, then GLFW are tried).",
    )
    add_render_arguments(p)
    add_overwrite_argument(p)
    add_progress_argument(p)
    p.set_defaults(func=run_render, renders=True)
