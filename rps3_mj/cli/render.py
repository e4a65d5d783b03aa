"""``rps3 render``: saved result(s) -> an H.264 video (offscreen MuJoCo rendering).

Every input is checked before a frame is rendered: each result file (a readable rps3 ``.npz``;
the message names the file and what is wrong), ``--out`` (a video suffix, not an existing file
unless ``--overwrite``), the frame rate, size, camera and frame count
(:func:`rps3_mj.outputs.video.check_video_request`). The video is written under a temporary
name and renamed when complete.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rps3_mj.cli.session import Session
from rps3_mj.cli.simulate import add_overwrite_argument
from rps3_mj.outputs.progress import progress_printer

__all__ = ["add_render", "run_render"]


def run_render(args: argparse.Namespace) -> int:
    """Do ``rps3 render``; returns the exit code (errors raise, see :func:`rps3_mj.cli.main`)."""
    from rps3_mj.outputs import video as render
    from rps3_mj.sim.results import Result

    session = getattr(args, "session", None)
    if session is None:
        session = Session("render", overwrite=getattr(args, "overwrite", False))
    out = Path(args.out)
    opts = render.render_options_from_args(args)
    session.activity = "checking the inputs"
    sources = [Path(p) for p in args.results]
    for src in sources:
        if src.resolve() == out.resolve():
            raise ValueError(f"--out {out} is one of the results to render")
    render.check_video_request(
        duration=0.0,
        panels=len(sources),
        fps=opts["fps"],
        size=opts["size"],
        camera=opts["camera"],
        slowmo=opts["slowmo"],
        out=out,
        max_frames=None,
    )
    session.outputs.check([out])
    results = [Result.load(src) for src in sources]
    eps = [render.Episode.from_result(r) for r in results]
    span = max(float(e.t[-1]) for e in eps) - min(float(e.t[0]) for e in eps)
    render.check_video_request(
        duration=span,
        panels=len(eps),
        fps=opts["fps"],
        size=opts["size"],
        camera=opts["camera"],
        slowmo=opts["slowmo"],
        out=out,
        max_frames=opts["max_frames"],
    )
    show = sys.stderr.isatty() if args.progress is None else bool(args.progress)
    session.activity = f"rendering {out}"
    stats = render.render_video(
        eps,
        out,
        progress=progress_printer(sys.stderr) if show else None,
        overwrite=session.outputs.overwrite,
        **opts,
    )
    session.outputs.record([stats.path])
    sys.stdout.write(f"wrote {stats.path} ({stats.frames} frames)\n")
    return 0


def add_render(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 render``."""
    from rps3_mj.outputs.video import add_render_arguments

    p = subparsers.add_parser(
        "render",
        help="render saved result(s) into an H.264 mp4 (offscreen)",
        description="Render one saved simulation result (.npz from rps3 simulate), or several "
        "side by side, into an mp4 with MuJoCo's offscreen renderer: the platform, "
        "a translucent ghost of the reference pose, legs coloured by force and an "
        "overlay with time, controller, scenario and tracking error. An existing "
        "--out is never replaced without --overwrite.",
    )
    add_render_arguments(p)
    add_overwrite_argument(p)
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    p.set_defaults(func=run_render)
