"""From simulation to hardware (issue 20): accuracy and chattering of every controller against
the control period, the measurement-to-actuation delay and the actuator bandwidth, on the MuJoCo
plant, with the sampled-loop theory beside it.

    python validate/implementation.py --out docs/implementation [--plant mujoco|analytic]
        [--controllers smc fl] [--duration S] [--quick] [--theory-only]

Two parts:

* **theory** (:mod:`rps3_mj.studies.sampled_loop`, runs now): FL's critical delay at the
  plant step and its critical control period without delay, from the characteristic polynomial
  of the exactly discretised loop; the continuous-time critical delay for comparison; the SMC's
  critical delay inside its boundary layer and the limit-cycle amplitude a delay causes beyond
  it (harmonic balance). Printed, and written to ``theory.json``.
* **simulation**: for each controller and each effect, runs from the ideal (1 ms period,
  no delay, 200 Hz actuator) outwards, and on until the controller leaves the accuracy band
  (the scenario's reaching band over the steady window) **and** diverges, extending the range
  when neither happened; ``implementation.csv``, ``implementation.md`` (boundaries per
  controller, theory vs simulation for FL) and one figure per effect. The delay and the
  bandwidth need ``run_scenario(..., implementation=...)`` (the loop of issue 20); without it
  the script says so and runs the control period alone, through the loop's own zero-order
  hold (``Scenario.control_dt``).

Every file is written to a temporary name in ``--out`` and renamed when complete.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import inspect
import io
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rps3_mj import SimulationDiverged
from rps3_mj.sim.effects import Implementation
from rps3_mj.sim.loop import run_scenario
from rps3_mj.sim.results import metrics
from rps3_mj.studies import sampled_loop as sl
from rps3_mj.studies import scenarios

AXES = ("phi", "theta", "Zc")
#: The sweeps from the ideal outwards (the first value of each is the ideal one): control
#: period (s), delay (s), actuator bandwidth (Hz; decreasing is "worse").
PERIODS = (1e-3, 2e-3, 4e-3, 5e-3, 8e-3, 10e-3, 20e-3, 25e-3, 40e-3, 50e-3, 80e-3, 100e-3)
DELAYS = (0.0, 1e-3, 2e-3, 3e-3, 4e-3, 5e-3, 8e-3, 10e-3, 20e-3, 30e-3, 40e-3, 45e-3, 50e-3)
BANDWIDTHS = (200.0, 100.0, 50.0, 30.0, 20.0, 10.0, 5.0, 3.0, 2.0, 1.0)
#: A sweep not yet at its divergence boundary is extended by this factor, at most this often.
EXTEND, MAX_EXTENSIONS = 1.5, 8


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------
# theory


def theory(sc) -> dict:
    """The sampled-loop predictions for the scenario's gains (per axis where they differ)."""
    fl, g = sc.fl_gains, sc.smc_gains
    dt = sc.control_dt
    out: dict = {"dt_s": dt, "fl": [], "smc": []}
    for k, axis in enumerate(AXES):
        kp, kd = float(fl.kp[k]), float(fl.kd[k])
        out["fl"].append(
            {
                "axis": axis,
                "kp": kp,
                "kd": kd,
                "critical_delay_s": sl.critical_delay(kp, kd, dt),
                "critical_delay_continuous_s": sl.continuous_critical_delay(kp, kd),
                "critical_period_s": sl.critical_period(kp, kd),
                "critical_period_jury_s": sl.jury_critical_period(kp, kd),
            }
        )
        gam, eta, eps, phi = (float(np.asarray(getattr(g, n))[k]) for n in
                              ("gamma", "eta", "eps", "boundary"))  # fmt: skip
        lkp, lkd = sl.smc_layer_gains(gam, eta, eps, phi)
        cycles = []
        for d in (2e-3, 3e-3, 4e-3, 5e-3, 10e-3, 20e-3):
            lc = sl.smc_limit_cycle(gam, eta, eps, phi, dt, d)
            cycles.append({"delay_s": d, **(dataclasses.asdict(lc) if lc else {})})
        out["smc"].append(
            {
                "axis": axis,
                "layer_gain_per_s": eps / phi,
                "layer_critical_delay_s": sl.critical_delay(lkp, lkd, dt, max_delay=0.1),
                "layer_critical_period_s": sl.critical_period(lkp, lkd, max_period=0.1),
                "limit_cycles": cycles,
            }
        )
    return out


def print_theory(th: dict, stream=sys.stdout) -> None:
    for r in th["fl"]:
        stream.write(
            f"FL {r['axis']:>5}: critical delay {r['critical_delay_s'] * 1e3:.3g} ms at T = "
            f"{th['dt_s'] * 1e3:g} ms (continuous {r['critical_delay_continuous_s'] * 1e3:.4g} "
            f"ms); critical control period {r['critical_period_s'] * 1e3:.4g} ms (Jury "
            f"{r['critical_period_jury_s'] * 1e3:.4g} ms)\n"
        )
    for r in th["smc"]:
        stream.write(
            f"SMC {r['axis']:>5}: boundary layer eps/Phi = {r['layer_gain_per_s']:.3g} 1/s, "
            f"stable to a delay of {r['layer_critical_delay_s'] * 1e3:.3g} ms, a period of "
            f"{r['layer_critical_period_s'] * 1e3:.3g} ms; limit cycle |e|: "
            + ", ".join(
                f"{c['delay_s'] * 1e3:g} ms: "
                + (
                    f"{c['e_amplitude'] * 1e3:.2g} {'mm' if r['axis'] == 'Zc' else 'mrad'}"
                    if "e_amplitude" in c
                    else "none"
                )
                for c in r["limit_cycles"]
            )
            + "\n"
        )


# ---------------------------------------------------------------------------------------------
# simulation


def loop_takes_effects() -> bool:
    """Whether the simulation loop applies implementation effects (issue 20's loop)."""
    return "implementation" in inspect.signature(run_scenario).parameters


def run_point(sc, controller: str, plant: str, duration: float, imp: Implementation) -> dict:
    """One run: accuracy (steady peak error / band, worst axis), chattering, divergence."""
    row = {"controller": controller, **imp.to_dict()}
    if loop_takes_effects():
        kw = {"implementation": imp}
    else:  # a control period alone: the loop's own zero-order hold (Scenario.control_dt)
        if not dataclasses.replace(imp, control_period=None).is_ideal:
            raise ValueError("only a control period runs without the loop of issue 20")
        sc, kw = dataclasses.replace(sc, control_dt=imp.control_period or sc.dt), {}
    try:
        res = run_scenario(sc, controller, plant=plant, duration=duration, **kw)
        status = "ok"
    except SimulationDiverged as exc:
        res, status = exc.result, "diverged"
    m = metrics(res, sc.reach_band, duration=duration) if len(res) >= 2 else None
    ratio = (
        float(np.max(np.asarray(m.peak_steady) / np.asarray(sc.reach_band)))
        if m is not None and status == "ok"
        else math.inf
    )
    row.update(
        status=status,
        peak_steady_over_band=ratio,
        in_band=bool(m is not None and m.converged),
        chattering_N_per_s=m.chattering if m else math.nan,
        hf_share=m.hf_share if m else math.nan,
        rms_force_N=m.rms_force if m else math.nan,
    )
    return row


def sweep(sc, controller, plant, duration, effect: str, values: Sequence[float]) -> list[dict]:
    """Runs along one effect until the controller has left the band and diverged (the list
    extended by :data:`EXTEND` when it ends before that), then the band boundary refined by
    bisection to one plant step (periods, delays) or 2 % (bandwidth)."""
    vals, rows = list(values), []
    extended = 0
    while vals:
        v = vals.pop(0)
        row = _run_value(sc, controller, plant, duration, effect, v)
        if row is None:
            continue
        rows.append(row)
        if row["status"] == "diverged":
            break
        if not vals and extended < MAX_EXTENSIONS:
            extended += 1
            vals.append(v / EXTEND if effect == "actuator_bandwidth" else v * EXTEND)
    inside = [r["value"] for r in rows if r["in_band"]]
    outside = [r["value"] for r in rows if not r["in_band"]]
    if inside and outside:
        worse = effect != "actuator_bandwidth"  # larger is worse, but for the bandwidth
        lo = max(inside) if worse else min(inside)
        hi = min(v for v in outside if (v > lo) == worse) if worse else max(outside)
        while (abs(hi - lo) > 1.5 * sc.dt) if worse else (abs(hi - lo) > 0.02 * lo):
            mid = round((lo + hi) / 2 / sc.dt) * sc.dt if worse else math.sqrt(lo * hi)
            row = _run_value(sc, controller, plant, duration, effect, mid)
            if row is None or mid in (lo, hi):
                break
            rows.append(row)
            lo, hi = (mid, hi) if row["in_band"] else (lo, mid)
    return sorted(rows, key=lambda r: r["value"])


def _run_value(sc, controller, plant, duration, effect, v) -> dict | None:
    """One run at value ``v`` of ``effect`` (snapped to whole plant steps; the duration to a
    whole number of control periods); None if no admissible record is near."""
    if effect in ("control_period", "delay"):
        v = round(v / sc.dt) * sc.dt
    if effect == "control_period":
        duration = v * max(2, round(duration / v))
    imp = Implementation(**{effect: v}) if v else Implementation()
    try:
        imp.validate(sc.dt, duration)
    except ValueError:
        return None
    row = run_point(sc, controller, plant, duration, imp)
    row.update(effect=effect, value=v, duration_s=duration)
    return row


def boundaries(rows: list[dict]) -> dict:
    """Per (controller, effect): the first value that leaves the band and the first that
    diverges (None: not reached in the sweep)."""
    out: dict = {}
    for r in rows:
        b = out.setdefault((r["controller"], r["effect"]), {"band": None, "diverged": None})
        if b["band"] is None and not r["in_band"]:
            b["band"] = r["value"]
        if b["diverged"] is None and r["status"] == "diverged":
            b["diverged"] = r["value"]
    return out


def write_tables(out: Path, rows: list[dict], th: dict) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    _write(out / "implementation.csv", buf.getvalue())
    unit = {"control_period": "s", "delay": "s", "actuator_bandwidth": "Hz"}
    lines = [
        "# Implementation effects: where each controller leaves the band and diverges",
        "",
        "| controller | effect | leaves the band at | diverges at |",
        "|---|---|---|---|",
    ]
    for (c, e), b in boundaries(rows).items():
        cells = ["not reached" if v is None else f"{v:g} {unit[e]}" for v in b.values()]
        lines.append(f"| {c.upper()} | {e} | {' | '.join(cells)} |")
    fl = th["fl"][0]
    b = boundaries(rows)
    lines += [
        "",
        (
            "FL, theory vs simulation. The linear loop's instability shows first as an error that "
            "grows out of the band; the nonlinear plant bounds it (a limit cycle) until a larger "
            "value makes the run diverge:"
        ),
        "",
    ]
    for e, key in (("delay", "critical_delay_s"), ("control_period", "critical_period_s")):
        sim = b.get(("fl", e), {})
        cells = [
            "not reached" if sim.get(k) is None else f"{sim[k] * 1e3:g} ms"
            for k in ("band", "diverged")
        ]
        lines.append(
            f"- {e}: theory {fl[key] * 1e3:.4g} ms; simulation leaves the band at {cells[0]}, "
            f"diverges at {cells[1]}"
        )
    _write(out / "implementation.md", "\n".join(lines) + "\n")


def write_figures(out: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for effect in sorted({r["effect"] for r in rows}):
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
        for c in sorted({r["controller"] for r in rows}):
            sel = [r for r in rows if r["effect"] == effect and r["controller"] == c]
            x = [r["value"] for r in sel]
            ax1.semilogy(x, [r["peak_steady_over_band"] for r in sel], "o-", label=c.upper())
            ax2.semilogy(x, [r["chattering_N_per_s"] for r in sel], "o-", label=c.upper())
        ax1.axhline(1.0, color="k", lw=0.8, ls="--")
        ax1.set(xlabel=effect, ylabel="peak steady |e| / band (worst axis)")
        ax2.set(xlabel=effect, ylabel="force total variation, steady (N/s)")
        ax1.legend()
        fig.tight_layout()
        tmp = out / f".{effect}.tmp{os.getpid()}.png"
        fig.savefig(tmp, dpi=120)
        plt.close(fig)
        os.replace(tmp, out / f"{effect}.png")


# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/implementation"))
    ap.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    ap.add_argument("--controllers", nargs="+", default=["smc", "fl"], choices=("smc", "fl"))
    ap.add_argument("--duration", type=float, default=None, help="s (default 10, quick 2)")
    ap.add_argument("--quick", action="store_true", help="2 s runs, every other grid value")
    ap.add_argument("--theory-only", action="store_true")
    args = ap.parse_args(argv)
    sc = scenarios.get("nominal")
    args.out.mkdir(parents=True, exist_ok=True)
    th = theory(sc)
    print_theory(th)
    _write(args.out / "theory.json", json.dumps(th, indent=1) + "\n")
    if args.theory_only:
        return 0
    grids = {"control_period": PERIODS, "delay": DELAYS, "actuator_bandwidth": BANDWIDTHS}
    if not loop_takes_effects():
        sys.stderr.write(
            "implementation.py: delay and actuator bandwidth skipped: rps3_mj.sim.loop."
            "run_scenario does not take implementation= yet (the loop of issue 20); the control "
            "period runs through the loop's own zero-order hold\n"
        )
        grids = {"control_period": PERIODS}
    duration = args.duration or (2.0 if args.quick else sc.duration)
    rows: list[dict] = []
    for c in args.controllers:
        for effect, values in grids.items():
            vals = values[::2] if args.quick else values
            rows += sweep(sc, c, args.plant, duration, effect, vals)
            print(f"{c} {effect}: {len(rows)} runs so far", flush=True)
    write_tables(args.out, rows, th)
    write_figures(args.out, rows)
    print(f"wrote implementation.csv, implementation.md and figures to {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
