"""Benchmark of offscreen video rendering (rps3_mj.outputs.video): ms per frame by stage, frames/s.

Renders a synthetic 2 s motion (no simulation needed) at several sizes, with and without the
overlay, in both qualities and side by side, and prints the cost per frame split into

- state:   interpolation, set_state (+ mj_forward), leg colours, mjv_updateScene
- render:  mjr_render + glReadPixels (+ the flip to top-down rows)
- overlay: text and colour bar = (render + overlay with the overlay) - (render without it);
           Mesa's llvmpipe runs GL commands lazily, so the overlay's own timer under-reports it
- encode:  handing the frame to ffmpeg (libx264 runs in its own process, in parallel; this
           blocks only when the encoder falls behind), plus finishing the file

Usage: python validate/bench_render.py --out build/bench_render [--seconds 2] [--quick]
Writes bench_render.csv and the videos under --out.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from rps3_mj import Params
from rps3_mj.model import kinematics as kin
from rps3_mj.outputs import video as render


def synthetic_episode(duration: float, controller: str = "SMC") -> render.Episode:
    """A 1 Hz tilt/heave motion with a lagging reference and forces around the static hold."""
    t = np.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    w = 2 * np.pi * 1.0
    x_ref = np.column_stack([0.1 * np.sin(w * t), 0.1 * np.cos(w * t), 0.5 + 0.05 * np.sin(w * t)])
    x = x_ref + 0.02 * np.exp(-2 * t)[:, None] * np.array([1.0, -1.0, 0.3])
    F = 170 + np.column_stack([150 * np.sin(w * t + a) for a in (0.0, 2.1, 4.2)])
    p = Params()
    return render.Episode(
        t, kin.full_pose(x, p), kin.full_pose(x_ref, p), F, controller=controller, scenario="bench"
    )


def run_case(
    out: Path,
    name: str,
    episodes: list[render.Episode],
    size: tuple[int, int],
    quality: str,
    overlay: bool,
) -> dict[str, float]:
    stats = render.render_video(
        episodes, out / f"{name}.mp4", size=size, quality=quality, overlay=overlay
    )
    ms = stats.ms_per_frame()
    return {
        "case": name,
        "width": size[0],
        "height": size[1],
        "panels": len(episodes),
        "quality": quality,
        "overlay": overlay,
        "frames": stats.frames,
        "backend": stats.backend,
        **{f"{k}_ms": round(v, 2) for k, v in ms.items()},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("build/bench_render"),
        help="folder for the CSV and the videos",
    )
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated (= video) seconds")
    ap.add_argument("--quick", action="store_true", help="only 640x480 and 1280x720, fast")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    smc, fl = synthetic_episode(args.seconds, "SMC"), synthetic_episode(args.seconds, "FL")
    sizes = [(640, 480), (1280, 720)] + ([] if args.quick else [(1920, 1080)])
    rows = []
    for w, h in sizes:
        for overlay in (False, True):
            rows.append(
                run_case(
                    args.out,
                    f"single_{w}x{h}_{'ov' if overlay else 'plain'}",
                    [smc],
                    (w, h),
                    "fast",
                    overlay,
                )
            )
    if not args.quick:
        rows.append(run_case(args.out, "single_1280x720_full", [smc], (1280, 720), "full", True))
    rows.append(run_case(args.out, "sbs_1280x480", [smc, fl], (1280, 480), "fast", True))
    rows.append(run_case(args.out, "sbs_1920x540", [smc, fl], (1920, 540), "fast", True))

    with open(args.out / "bench_render.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    plain = {
        (r["width"], r["height"]): r
        for r in rows
        if r["panels"] == 1 and not r["overlay"] and r["quality"] == "fast"
    }
    print(f"backend {rows[0]['backend']}; {rows[0]['frames']} frames per case; ms per frame")
    print(
        f"{'case':28s} {'state':>7s} {'render':>7s} {'overlay':>7s} {'encode':>7s} "
        f"{'total':>7s} {'frames/s':>8s}"
    )
    for r in rows:
        base = plain.get((r["width"], r["height"]))
        render_ms = r["render_ms"] + r["overlay_ms"]
        if r["overlay"] and base is not None and r["quality"] == "fast":
            overlay_ms = max(render_ms - base["render_ms"] - base["overlay_ms"], 0.0)
            render_ms -= overlay_ms
        else:
            overlay_ms = r["overlay_ms"]
            render_ms = r["render_ms"]
        print(
            f"{r['case']:28s} {r['state_ms']:7.1f} {render_ms:7.1f} {overlay_ms:7.1f} "
            f"{r['encode_ms']:7.1f} {r['total_ms']:7.1f} {1e3 / r['total_ms']:8.1f}"
        )
    print(f"wrote {args.out / 'bench_render.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
