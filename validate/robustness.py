"""The built-in robustness studies and the paper's claims (c)-(f) as probabilities.

    python validate/robustness.py --out docs/robustness [--draws 1000] [--duration 10]
        [--mujoco-draws 100] [--disturbance-draws N] [--pose-draws N] [--encoder-draws N]
        [--workers N] [--scheduler local|ADDRESS] [--study NAME ...]
    python validate/robustness.py --bench [--draws 1000] [--duration 10]   # time a sweep

Studies (each a ``rps3 sweep`` folder under ``--out``, resumable, with its spec.toml,
summary.csv, figures/ and report.md):

* ``uncertainty``: the controller's model off by uniform random errors within
  ``scale x`` Table 1's deviations (R -12.5 %, r -16.7 %, m_p -10 %, inertias -10 % as one
  factor), scale 0, 0.5, 1, 1.5, 2; both controllers; analytic plant.
  ``uncertainty_mujoco``: the first draws (same seed) at scale 1 and 2 on the MuJoCo plant.
* ``disturbance``: step and 1 Hz sine leg-force disturbances of 0-300 N with the uncertainty
  box at scale 1.
* ``sensing_pose`` / ``sensing_encoders``: white noise on the pose sensor (rad, rad, m) or on
  the leg encoders (m), exact model (scale 0) and the box at scale 1 (draws / 10 and
  draws / 25 per level by default: the encoder runs take a forward kinematics per run and
  step).

SIGINT / SIGTERM stop it cleanly (finished chunks kept; exit 130 / 143); the same command
resumes.

Then ``report.md`` in ``--out``: where each of the paper's claims (c)-(f) holds, with what
probability (95% Wilson intervals), and where it breaks. Only the public API is used.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rps3_mj.cli.session import Interrupted, catch_signals
from rps3_mj.outputs.sweep_report import write_outputs
from rps3_mj.studies.robustness.builtin import STUDIES, study_spec, table1_box
from rps3_mj.studies.robustness.execute import run_study
from rps3_mj.studies.robustness.spec import StudySpec, parse_spec
from rps3_mj.studies.robustness.store import atomic_write
from rps3_mj.studies.robustness.summary import wilson_interval

AXES = ("phi", "theta", "Zc")
UNITS = ("rad", "rad", "m")


# --------------------------------------------------------------------------------------------
# the claims
# --------------------------------------------------------------------------------------------
def _p(k: int, n: int) -> str:
    if n == 0:
        return "n/a (no runs)"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.3f} (95% CI {lo:.3f}-{hi:.3f})"


def _pairs(rows: Sequence[dict], point: int) -> list[tuple[dict, dict]]:
    by: dict[int, dict] = {}
    for r in rows:
        if r["point"] == point:
            by.setdefault(r["sample"], {})[r["controller"]] = r
    return [(v["smc"], v["fl"]) for _, v in sorted(by.items()) if len(v) == 2]


def _ok(r: dict) -> bool:
    return r["status"] == "ok"


def _rms(r: dict, k: int) -> float:
    return float(r[f"rms_steady_{AXES[k]}_{UNITS[k]}"])


def _fmt_level(g: dict) -> str:
    return ", ".join(
        f"{k.split('.')[-1]} {v:g}" if isinstance(v, float) else f"{k.split('.')[-1]} {v}"
        for k, v in g.items()
    )


def claim_c(spec: StudySpec, rows: Sequence[dict]) -> tuple[list[str], dict]:
    out, probs = [], {}
    for pt in spec.points:
        pairs = [(s, f) for s, f in _pairs(rows, pt.index) if _ok(s) and _ok(f)]
        k = sum(s["peak_force_N"] < f["peak_force_N"] for s, f in pairs)
        probs[_fmt_level(pt.grid_values)] = (k, len(pairs))
        out.append(f"{_fmt_level(pt.grid_values)}: {_p(k, len(pairs))}")
    return out, probs


def claim_f(spec: StudySpec, rows: Sequence[dict]) -> tuple[list[str], dict]:
    """(f): FL's steady RMS error >= 10x its exact-model value on some axis AND SMC inside
    the band. The exact-model value of a draw is FL's run of the same sample at the grid point
    with ``mismatch.scale = 0`` and the same other grid values (the same sensor noise: the
    noise depends on the sample only)."""
    scale_key = "mismatch.scale"
    if not any(pt.grid_values.get(scale_key) == 0.0 for pt in spec.points):
        return ["(needs the scale-0 level)"], {}

    def others(pt):
        return tuple((k, v) for k, v in pt.grid_values.items() if k != scale_key)

    zero = {others(pt): pt.index for pt in spec.points if pt.grid_values[scale_key] == 0.0}
    fl_rms = {
        (r["point"], r["sample"]): [_rms(r, k) for k in range(3)]
        for r in rows
        if r["controller"] == "fl" and _ok(r)
    }
    out, probs = [], {}
    for pt in spec.points:
        if pt.grid_values[scale_key] == 0.0 or others(pt) not in zero:
            continue
        z = zero[others(pt)]
        pairs = [
            (s, f)
            for s, f in _pairs(rows, pt.index)
            if s["status"] != "infeasible" and f["status"] != "infeasible"
        ]
        n = len(pairs)
        degr = []
        for _, f in pairs:
            ref = fl_rms.get((z, f["sample"]))
            degr.append(
                bool(
                    _ok(f)
                    and ref is not None
                    and max(_rms(f, k) / ref[k] if ref[k] > 0 else math.inf for k in range(3))
                    >= 10.0
                )
            )
        smc_in = [bool(s["success"]) for s, _ in pairs]
        both = sum(d and s for d, s in zip(degr, smc_in))
        level = _fmt_level(pt.grid_values)
        probs[level] = (both, n)
        out.append(
            f"{level}: (f) holds in {_p(both, n)}; SMC inside the band "
            f"{_p(sum(smc_in), n)}; FL degraded >= 10x {_p(sum(degr), n)}; FL inside "
            f"the band {_p(sum(bool(f['success']) for _, f in pairs), n)}"
        )
    return out, probs


def claim_d_e(spec: StudySpec, rows: Sequence[dict]) -> tuple[list[str], list[str], dict, dict]:
    d_lines, e_lines, d_probs, e_probs = [], [], {}, {}
    band_z = spec.points[0].band[2]
    for pt in spec.points:
        kind = pt.grid_values.get("disturbance.kind")
        amp = pt.grid_values.get("disturbance.amplitude")
        pairs = [(s, f) for s, f in _pairs(rows, pt.index) if _ok(s) and _ok(f)]
        n = len(pairs)
        if kind == "step":
            k = sum(
                abs(f["mean_steady_Zc_m"]) > band_z >= abs(s["mean_steady_Zc_m"]) for s, f in pairs
            )
            fl_off = sorted(abs(f["mean_steady_Zc_m"]) for _, f in pairs)
            smc_off = sorted(abs(s["mean_steady_Zc_m"]) for s, _ in pairs)
            margin = sorted(float(s["smc_eps_margin"]) for s, _ in pairs)
            med = lambda v: v[len(v) // 2] if v else math.nan
            d_probs[f"step {amp:g} N"] = (k, n)
            d_lines.append(
                f"step {amp:g} N: {_p(k, n)}; median |Zc offset| FL "
                f"{med(fl_off) * 1e3:.3g} mm, SMC {med(smc_off) * 1e3:.3g} mm; "
                f"SMC success {_p(sum(bool(s['success']) for s, _ in pairs), n)}; "
                f"median SMC eps / f_m {med(margin):.3g}"
            )
        elif kind == "sine":
            k = sum(all(_rms(s, j) < _rms(f, j) for j in range(3)) for s, f in pairs)
            e_probs[f"sine {amp:g} N"] = (k, n)
            e_lines.append(
                f"sine {amp:g} N: {_p(k, n)}; SMC success "
                f"{_p(sum(bool(s['success']) for s, _ in pairs), n)}, FL success "
                f"{_p(sum(bool(f['success']) for _, f in pairs), n)}"
            )
    return d_lines, e_lines, d_probs, e_probs


def where(probs: dict) -> str:
    """Levels where a claim holds (P >= 0.95), is uncertain, or breaks (P < 0.5), each with
    its fraction and 95% Wilson interval."""
    groups: dict[str, list[str]] = {
        "holds (P >= 0.95)": [],
        "uncertain (0.5 <= P < 0.95)": [],
        "breaks (P < 0.5)": [],
    }
    for level, (k, n) in probs.items():
        if n == 0:
            continue
        p = k / n
        lo, hi = wilson_interval(k, n)
        key = (
            "holds (P >= 0.95)"
            if p >= 0.95
            else "breaks (P < 0.5)"
            if p < 0.5
            else "uncertain (0.5 <= P < 0.95)"
        )
        groups[key].append(f"{level} {p:.3f} [{lo:.3f}, {hi:.3f}]")
    return "; ".join(f"{k}: {', '.join(v)}" for k, v in groups.items() if v) or "no runs"


def plants_agree(
    an_spec: StudySpec, an_rows: Sequence[dict], mj_spec: StudySpec, mj_rows: Sequence[dict]
) -> list[str]:
    """Paired by draw: the MuJoCo study uses the same seed, so sample i is the same draw."""
    out = []
    an_scale = {pt.grid_values["mismatch.scale"]: pt.index for pt in an_spec.points}
    for pt in mj_spec.points:
        scale = pt.grid_values["mismatch.scale"]
        if scale not in an_scale:
            continue
        a = {(r["sample"], r["controller"]): r for r in an_rows if r["point"] == an_scale[scale]}
        rel, succ_same, n = [], 0, 0
        for r in mj_rows:
            if r["point"] != pt.index or (r["sample"], r["controller"]) not in a:
                continue
            q = a[(r["sample"], r["controller"])]
            if not (_ok(r) and _ok(q)):
                continue
            n += 1
            succ_same += bool(r["success"]) == bool(q["success"])
            for k in range(3):
                if _rms(q, k) > 0:
                    rel.append(abs(_rms(r, k) / _rms(q, k) - 1.0))
            rel.append(abs(r["peak_force_N"] / q["peak_force_N"] - 1.0))
        if n:
            rel.sort()
            out.append(
                f"scale {scale:g}: {n} paired runs; success verdict identical in "
                f"{succ_same}/{n}; |relative difference| of steady RMS errors and peak "
                f"force: median {rel[len(rel) // 2]:.2g}, max {rel[-1]:.2g}"
            )
    return out


def write_report(
    out: Path, results: dict[str, tuple[StudySpec, list[dict], float]], args: argparse.Namespace
) -> Path:
    lines = [
        "# Robustness of the paper's claims: Monte-Carlo studies",
        "",
        "Generated by `python validate/robustness.py --out docs/robustness "
        f"--draws {args.draws} --duration {args.duration:g} --mujoco-draws "
        f"{args.mujoco_draws}"
        + "".join(
            f" --{k.replace('_', '-')} {getattr(args, k)}"
            for k in ("disturbance_draws", "pose_draws", "encoder_draws")
            if getattr(args, k, None) is not None
        )
        + "` (`rps3 sweep` folders, one per study, each with its "
        "`spec.toml`, `summary.csv` (one row per run), `figures/` and `report.md`). "
        "Probabilities are fractions of random draws with 95% Wilson intervals. Every "
        "error is the TRUE error (true state minus reference) over the second half of "
        "the run; success = inside the band (2 mrad, 2 mrad, 1 mm) on every axis over "
        "that window.",
        "",
    ]
    for note in args.note or ():
        lines += [f"**Note.** {note}", ""]
    for name, (spec, rows, wall) in results.items():
        p0 = spec.points[0]
        lines.append(
            f"- `{name}/`: {spec.n_runs} runs ({len(spec.points)} grid points x "
            f"{spec.samples} draws x 2 controllers), {p0.plant_name} plant, "
            f"{p0.duration:g} s per run, {wall:.0f} s wall on this machine."
        )
    lines.append("")
    head = len(lines)
    verdicts: list[str] = []
    if "uncertainty" in results:
        spec, rows, _ = results["uncertainty"]
        f_lines, f_probs = claim_f(spec, rows)
        verdicts.append(f"- **(f)** model error (pose sensing): {where(f_probs)}.")
        lines += [
            "## (f) Parameter uncertainty: FL degrades, SMC stays accurate",
            "",
            "The controller's model is off by independent uniform errors within "
            "`scale x` Table 1's deviations (R 12.5 %, r 16.7 %, m_p 10 %, the three "
            "inertias together 10 %); the plant is nominal; pose sensing. (f) holds "
            "for a draw when FL's steady RMS error is at least 10x its exact-model "
            "value on some axis and SMC stays inside the band.",
            "",
        ]
        lines += [f"- {x}" for x in f_lines]
        lines += [
            "",
            "## (c) SMC needs less peak force than FL",
            "",
            "Same draws, both controllers; fraction of draws where SMC's peak |F_i| is "
            "below FL's, per uncertainty level:",
            "",
        ]
        c_lines, c_probs = claim_c(spec, rows)
        lines += [f"- {x}" for x in c_lines]
        verdicts.append(f"- **(c)** peak force, model error: {where(c_probs)}.")
        lines.append("")
    if "uncertainty_mujoco" in results and "uncertainty" in results:
        a, m = results["uncertainty"], results["uncertainty_mujoco"]
        lines += [
            "## The two plants agree statistically",
            "",
            f"The MuJoCo study runs the first {m[0].samples} draws of the analytic "
            "study (same seed, same sample index = same draw) on the MuJoCo plant:",
            "",
        ]
        lines += [f"- {x}" for x in plants_agree(a[0], a[1], m[0], m[1])]
        lines += ["", "Success rates on MuJoCo:", ""]
        lines += [f"- {x}" for x in _success_lines(*m[:2])]
        lines.append("")
    if "disturbance" in results:
        spec, rows, _ = results["disturbance"]
        d_lines, e_lines, d_probs, e_probs = claim_d_e(spec, rows)
        verdicts.append(f"- **(d)** step disturbance, model error at scale 1: {where(d_probs)}.")
        verdicts.append(f"- **(e)** sine disturbance, model error at scale 1: {where(e_probs)}.")
        lines += [
            "## (d) Step disturbance: FL keeps a Zc offset beyond the band, SMC does not",
            "",
            "With the uncertainty box at scale 1 (the paper's magnitude of model "
            "error, random direction); (d) holds for a draw when FL's |mean steady Zc "
            "error| exceeds 1 mm and SMC's does not.",
            "",
        ]
        lines += [f"- {x}" for x in d_lines]
        lines += [
            "",
            "## (e) 1 Hz sine disturbance: SMC tracks every axis better than FL",
            "",
            "(e) holds for a draw when SMC's steady RMS error is below FL's on every axis.",
            "",
        ]
        lines += [f"- {x}" for x in e_lines]
        lines += ["", "(c) under disturbances (SMC's peak force below FL's):", ""]
        c_lines, c_probs = claim_c(spec, rows)
        lines += [f"- {x}" for x in c_lines]
        verdicts.append(f"- **(c)** peak force, disturbances: {where(c_probs)}.")
        lines.append("")
    for name, what in (("sensing_pose", "pose sensor"), ("sensing_encoders", "leg encoders")):
        if name in results:
            spec, rows, _ = results[name]
            lines += [
                f"## Sensing: white noise on the {what}",
                "",
                "Success rate per (model error scale, noise std):",
                "",
            ]
            lines += [f"- {x}" for x in _success_lines(spec, rows)]
            f_lines, f_probs = claim_f(spec, rows)
            lines += [
                "",
                f"(f) with the {what} (FL's exact-model value: the same draw's noise at scale 0):",
                "",
            ]
            lines += [f"- {x}" for x in f_lines]
            acc = {}
            for pt in spec.points:
                pairs = [(s_, f) for s_, f in _pairs(rows, pt.index) if _ok(s_) and _ok(f)]
                acc[_fmt_level(pt.grid_values)] = (
                    sum(all(_rms(s_, j) < _rms(f, j) for j in range(3)) for s_, f in pairs),
                    len(pairs),
                )
            lines += ["", "SMC's steady RMS error below FL's on every axis:", ""]
            lines += [f"- {lv}: {_p(k, n)}" for lv, (k, n) in acc.items()]
            lines.append("")
            smc = {
                f"{_fmt_level(pt.grid_values)}": (
                    sum(
                        bool(r["success"])
                        for r in rows
                        if r["point"] == pt.index
                        and r["controller"] == "smc"
                        and r["status"] != "infeasible"
                    ),
                    sum(
                        1
                        for r in rows
                        if r["point"] == pt.index
                        and r["controller"] == "smc"
                        and r["status"] != "infeasible"
                    ),
                )
                for pt in spec.points
            }
            verdicts.append(f"- **(f)** model error, {what}: {where(f_probs)}.")
            verdicts.append(f"- **SMC inside the band**, {what}: {where(smc)}.")
            verdicts.append(f"- **SMC more accurate than FL on every axis**, {what}: {where(acc)}.")
    lines[head:head] = (
        [
            "## Where each claim holds and where it breaks",
            "",
            "Per level, the probability that the claim holds for a random draw: "
            "the fraction of draws, then its 95% Wilson interval in brackets "
            "(the sections below give the counts and what was measured). A level "
            "is listed as holding when P >= 0.95, breaking when P < 0.5:",
            "",
        ]
        + verdicts
        + [""]
    )
    path = out / "report.md"
    atomic_write(path, "\n".join(lines))
    return path


def _success_lines(spec: StudySpec, rows: Sequence[dict]) -> list[str]:
    out = []
    for pt in spec.points:
        parts = []
        for c in spec.controllers:
            rs = [
                r
                for r in rows
                if r["point"] == pt.index and r["controller"] == c and r["status"] != "infeasible"
            ]
            parts.append(f"{c.upper()} {_p(sum(bool(r['success']) for r in rs), len(rs))}")
            div = sum(r["status"] == "diverged" for r in rs)
            if div:
                parts[-1] += f", {div} diverged"
        out.append(f"{_fmt_level(pt.grid_values)}: " + "; ".join(parts))
    return out


# --------------------------------------------------------------------------------------------
def _progress(name: str):
    t0 = time.perf_counter()

    def show(done: int, total: int) -> None:
        wall = time.perf_counter() - t0
        sys.stderr.write(f"\r{name}: {done}/{total} runs, {wall:.0f} s")
        sys.stderr.flush()

    return show


def bench(args: argparse.Namespace) -> int:
    raw = {
        "study": {
            "name": "bench",
            "controllers": ["smc", "fl"],
            "plant": "analytic",
            "duration": args.duration,
            "samples": args.draws // 2,
            "seed": 1,
        },
        "mismatch": table1_box(),
    }
    if args.chunk is not None:
        raw["study"]["chunk"] = args.chunk
    spec = parse_spec(raw)
    out = Path(args.out) / "bench"
    if (out / "spec.json").exists():
        sys.stderr.write(f"{out} exists: remove it to time a fresh sweep\n")
        return 2
    t0 = time.perf_counter()
    store, _ = run_study(
        spec, out, workers=args.workers, scheduler=args.scheduler, progress=_progress("bench")
    )
    wall = time.perf_counter() - t0
    sys.stderr.write("\n")
    print(
        f"sweep_analytic: {spec.n_runs} runs of {args.duration:g} s (analytic plant, SMC + "
        f"FL, random model error), {args.workers} worker(s), chunks of "
        f"{store.spec.chunk}: {wall:.1f} s wall, load {_load()}, "
        f"{spec.n_runs / wall:.2f} runs/s, "
        f"{wall / (spec.n_runs * args.duration / 1e-3) * 1e6 * args.workers:.0f} "
        f"us per run-step per worker"
    )
    return 0


def _load() -> str:
    import os

    return " ".join(f"{v:.2f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the studies (or ``--bench``); SIGINT / SIGTERM stop it cleanly: the finished
    chunks stay in each study's folder (the same command resumes), one line on stderr, exit
    status 130 / 143."""
    args = _parser().parse_args(argv)
    state = {"study": None}
    with catch_signals():
        try:
            return bench(args) if args.bench else run_all(args, state)
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
            where = args.out / (state["study"] or "bench")
            sys.stderr.write(
                f"\nrobustness: interrupted ({signal.Signals(signum).name}); "
                f"finished chunks are kept in {where}/chunks; run the same "
                f"command again to resume\n"
            )
            return 128 + signum


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/robustness"))
    ap.add_argument("--draws", type=int, default=1000, help="draws per uncertainty level")
    ap.add_argument(
        "--mujoco-draws",
        type=int,
        default=100,
        help="draws per level of the MuJoCo subset (the analytic study's first)",
    )
    ap.add_argument(
        "--disturbance-draws",
        type=int,
        default=None,
        help="draws per disturbance level (default draws / 10)",
    )
    ap.add_argument(
        "--pose-draws",
        type=int,
        default=None,
        help="draws per pose-noise level (default draws / 10)",
    )
    ap.add_argument(
        "--encoder-draws",
        type=int,
        default=None,
        help="draws per encoder-noise level (default draws / 25)",
    )
    ap.add_argument("--duration", type=float, default=10.0, help="s per run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="--bench: runs per chunk (default: chosen by run_study, as rps3 sweep)",
    )
    ap.add_argument(
        "--study", action="append", choices=STUDIES, help="run only these studies (default: all)"
    )
    ap.add_argument(
        "--note",
        action="append",
        help="a paragraph for the top of report.md (e.g. why a study is smaller)",
    )
    ap.add_argument(
        "--bench", action="store_true", help="time one sweep of --draws analytic runs instead"
    )
    return ap


def run_all(args: argparse.Namespace, state: dict) -> int:
    """Run the selected studies into ``args.out`` and write the report (``state["study"]``
    names the study running, for the interrupt message)."""
    results: dict[str, tuple[StudySpec, list[dict], float]] = {}
    for name in args.study or STUDIES:
        state["study"] = name
        spec = study_spec(
            name,
            draws=args.draws,
            duration=args.duration,
            mujoco_draws=args.mujoco_draws,
            disturbance_draws=args.disturbance_draws,
            pose_draws=args.pose_draws,
            encoder_draws=args.encoder_draws,
        )
        t0 = time.perf_counter()
        store, outcome = run_study(
            spec,
            args.out / name,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=_progress(name),
        )
        wall = store.add_wall_time(time.perf_counter() - t0, outcome.ran_runs) or 0.0
        sys.stderr.write("\n")
        write_outputs(store, elapsed_s=wall)
        results[name] = (spec, store.rows(), wall)
    path = write_report(args.out, results, args)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
