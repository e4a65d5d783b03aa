"""Leg-mass study: FL and SMC on a plant with legs of 0-3 kg, the controller's model with
massless legs (the paper's) or knowing them. Thin script over ``rps3_mj.studies.leg_mass``.

    python validate/leg_mass_study.py --out docs/leg_mass [--plant mujoco|analytic]
        [--masses 0 0.5 1 ...] [--duration S] [--workers N] [--quick]

Writes into --out: ``leg_mass.csv`` and ``leg_mass.md`` (one table, a row per run),
``leg_mass.png`` (one figure), ``leg_mass.json`` (rows, band limits, settings). Every file is
written to a temporary name in the same folder and then renamed.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.studies import leg_mass as lm
from rps3_mj.studies import scenarios

#: display scale per axis: mrad, mrad, mm
SCALE = (1e3, 1e3, 1e3)
UNITS = ("mrad", "mrad", "mm")
LABEL = {"massless": "(a) massless-leg model", "legs": "(b) knows the legs"}


def _write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _fmt_t(t: float) -> str:
    return "never" if math.isinf(t) else f"{t:.3f}"


def _fmt3(values) -> str:
    return " / ".join(f"{s * v:.3g}" for s, v in zip(SCALE, values, strict=True))


def table_md(rows: list[lm.LegMassRow]) -> str:
    head = (
        "| leg mass (kg) | controller | model | RMS e, 2nd half (mrad / mrad / mm) | "
        "peak abs(e), 2nd half | reaching time (s) phi / theta / Zc | peak abs(F) (N) | "
        "meets band |\n|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {r.case.mass:.2f} | {r.case.controller.upper()} | {r.case.model} | "
        f"{_fmt3(r.rms_steady)} | {_fmt3(r.peak_steady)} | "
        f"{' / '.join(_fmt_t(t) for t in r.reaching_time)} | {r.peak_force:.1f} | "
        f"{'yes' if r.meets_band else 'NO'}{'' if r.status == 'ok' else ' (diverged)'} |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"


def table_csv(rows: list[lm.LegMassRow]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["leg_mass_kg", "controller", "model", "status"]
        + [f"rms_steady_{a}" for a in X_NAMES]
        + [f"peak_steady_{a}" for a in X_NAMES]
        + [f"reaching_time_{a}_s" for a in X_NAMES]
        + ["peak_force_N", "meets_band"]
    )
    for r in rows:
        w.writerow(
            [
                r.case.mass,
                r.case.controller,
                r.case.model,
                r.status,
                *(f"{v:.6e}" for v in r.rms_steady),
                *(f"{v:.6e}" for v in r.peak_steady),
                *(f"{v:.4f}" for v in r.reaching_time),
                f"{r.peak_force:.3f}",
                int(r.meets_band),
            ]
        )
    return buf.getvalue()


def figure(rows: list[lm.LegMassRow], band, title: str) -> bytes:
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
    colors = {"fl": "tab:orange", "smc": "tab:blue"}
    styles = {"massless": "--", "legs": "-"}
    for c in ("fl", "smc"):
        for model in lm.MODELS:
            sel = [r for r in rows if r.case.controller == c and r.case.model == model]
            if not sel:
                continue
            m = [r.case.mass for r in sel]
            kw = dict(
                color=colors[c],
                ls=styles[model],
                marker="o",
                ms=3,
                label=f"{c.upper()} {LABEL[model]}",
            )
            ax[0].semilogy(m, [r.band_ratio for r in sel], **kw)
            reach = [max(r.reaching_time) for r in sel]
            ax[1].semilogy(m, [t if math.isfinite(t) else math.nan for t in reach], **kw)
            never = [mm for mm, t in zip(m, reach, strict=True) if not math.isfinite(t)]
            if never:
                ax[1].plot(never, [10.0] * len(never), ls="", marker="x", color=colors[c])
            ax[2].plot(m, [r.peak_force for r in sel], **kw)
    ax[0].axhline(1.0, color="k", lw=0.8)
    ax[0].set_ylabel("max over axes of peak |e| (2nd half) / band")
    ax[0].set_title(f"steady error relative to the band {_fmt3(band)} mrad/mrad/mm")
    ax[1].set_ylabel("reaching time, slowest axis (s); x at top = never")
    ax[1].set_title("reaching time")
    ax[2].set_ylabel("peak |F| (N)")
    ax[2].set_title("peak leg force")
    for a in ax:
        a.set_xlabel("leg mass per leg (kg)")
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    ap.add_argument("--scenario", default="nominal")
    ap.add_argument("--masses", type=float, nargs="+", default=list(lm.MASSES))
    ap.add_argument("--duration", type=float, default=None, help="s (default: the scenario's)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument(
        "--from-json",
        type=Path,
        default=None,
        help="re-render the table and figure from a leg_mass.json (no simulation)",
    )
    ap.add_argument("--quick", action="store_true", help="smoke run: masses 0 and 3 kg, 1.5 s")
    args = ap.parse_args(argv)
    if args.quick:
        args.masses = [0.0, 3.0]
        args.duration = 1.5 if args.duration is None else args.duration
    if any(not (math.isfinite(m) and m >= 0.0) for m in args.masses):
        print("error: --masses must be finite and >= 0 kg", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def progress(r: lm.LegMassRow) -> None:
        print(
            f"  {r.case.mass:5.2f} kg {r.case.controller:>3} {r.case.model:>8}: "
            f"peak/band {r.band_ratio:7.3f}, reaching {max(r.reaching_time):.3f} s, "
            f"peak F {r.peak_force:6.1f} N  [{time.perf_counter() - t0:6.1f} s]",
            flush=True,
        )

    if args.from_json is not None:
        saved = json.loads(args.from_json.read_text(encoding="utf-8"))
        st = saved["settings"]
        args.plant, args.scenario, args.duration = st["plant"], st["scenario"], st["duration_s"]
        args.masses = st["masses_kg"]
        rows = [
            lm.LegMassRow(
                case=lm.LegMassCase(
                    r["mass_kg"],
                    r["controller"],
                    r["model"],
                    args.scenario,
                    args.plant,
                    args.duration,
                ),
                status=r["status"],
                rms_steady=tuple(r["rms_steady"]),
                peak_steady=tuple(r["peak_steady"]),
                reaching_time=tuple(float(t) for t in r["reaching_time"]),
                peak_force=r["peak_force"],
                band=tuple(st["band"]),
            )
            for r in saved["rows"]
        ]
        sim_wall = float(saved.get("wall_time_s", math.nan))
    else:
        rows = lm.run_study(
            sorted(set(args.masses)),
            scenario=args.scenario,
            plant=args.plant,
            duration=args.duration,
            workers=args.workers,
            progress=progress,
        )
        sim_wall = time.perf_counter() - t0
    band = rows[0].band
    limits = {
        c: dict(
            zip(
                ("first_failing_mass_kg", "band_crossing_mass_kg"),
                lm.band_limit(rows, c),
                strict=True,
            )
        )
        for c in ("fl", "smc")
    }
    limits_b = {
        c: dict(
            zip(
                ("first_failing_mass_kg", "band_crossing_mass_kg"),
                lm.band_limit(rows, c, "legs"),
                strict=True,
            )
        )
        for c in ("fl", "smc")
    }
    _write(args.out / "leg_mass.md", table_md(rows).encode())
    _write(args.out / "leg_mass.csv", table_csv(rows).encode())
    duration = args.duration or scenarios.get(args.scenario).duration
    title = (
        f"leg mass study: scenario {args.scenario}, {args.plant} plant, {duration:g} s "
        f"runs; (a) controller assumes massless legs, (b) knows them"
    )
    _write(args.out / "leg_mass.png", figure(rows, band, title))

    def js(v):
        return v if not (isinstance(v, float) and math.isinf(v)) else "inf"

    payload = {
        "settings": {
            "plant": args.plant,
            "scenario": args.scenario,
            "masses_kg": sorted(set(args.masses)),
            "duration_s": args.duration,
            "band": list(band),
        },
        "band_limit_massless_model": limits,
        "band_limit_legs_model": limits_b,
        "wall_time_s": sim_wall,
        "rows": [
            {
                "mass_kg": r.case.mass,
                "controller": r.case.controller,
                "model": r.case.model,
                "status": r.status,
                "rms_steady": list(r.rms_steady),
                "peak_steady": list(r.peak_steady),
                "reaching_time": [js(t) for t in r.reaching_time],
                "peak_force": r.peak_force,
                "meets_band": r.meets_band,
            }
            for r in rows
        ],
    }
    _write(args.out / "leg_mass.json", json.dumps(payload, indent=1).encode())
    for c in ("fl", "smc"):
        first, interp = lm.band_limit(rows, c)
        print(
            f"{c.upper()} with the massless-leg model: first studied mass outside the band "
            f"{first} kg; steady peak error reaches the band at {interp} kg (interpolated)"
        )
    print(f"wrote {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
