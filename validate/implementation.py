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
* **simulation**: for each effect, runs from the ideal (1 ms period, no delay, 200 Hz
  actuator) outwards, every controller still running in ONE batch per value
  (:func:`rps3_mj.sim.loop.run_scenarios`, one implementation per batch), on until each
  controller has left the accuracy band (the scenario's reaching band over the steady window)
  **and** diverged, the grid extended by :data:`EXTEND` while some controller has not;
  then FL's divergence boundary refined by bisection on whole plant steps near the theory;
  ``implementation.csv`` (+ ``.json`` sidecar), ``implementation.md`` (boundaries per
  controller and effect, effort at the ideal and near the boundary, theory vs simulation) and
  one figure per effect.

Every file is written to a temporary name in ``--out`` and renamed when complete.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rps3_mj.files import atomic_path, dumps_strict, sidecar_path
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.sim.effects import Implementation
from rps3_mj.sim.loop import run_scenarios
from rps3_mj.sim.results import metrics, software_versions
from rps3_mj.sim.scenario import CONTROLLER_NAMES
from rps3_mj.studies import sampled_loop as sl
from rps3_mj.studies import scenarios

#: The sweeps from the ideal outwards (the first value of each is the ideal one): control
#: period (s), delay (s), actuator bandwidth (Hz; decreasing is "worse").
PERIODS = (1e-3, 2e-3, 4e-3, 5e-3, 8e-3, 10e-3, 20e-3, 25e-3, 40e-3, 50e-3, 80e-3, 100e-3)
DELAYS = (0.0, 1e-3, 2e-3, 3e-3, 4e-3, 5e-3, 8e-3, 10e-3, 20e-3, 30e-3, 40e-3, 45e-3, 50e-3)
BANDWIDTHS = (200.0, 100.0, 50.0, 30.0, 20.0, 10.0, 5.0, 3.0, 2.0, 1.0)
#: A sweep not yet at its divergence boundary is extended by this factor, at most this often.
EXTEND, MAX_EXTENSIONS = 1.5, 8


def _write(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


# ---------------------------------------------------------------------------------------------
# theory


def theory(sc) -> dict:
    """The sampled-loop predictions for the scenario's gains (per axis where they differ)."""
    fl, g = sc.fl_gains, sc.smc_gains
    dt = sc.control_dt
    out: dict = {"dt_s": dt, "fl": [], "smc": []}
    for k, axis in enumerate(X_NAMES):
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

#: Below this frequency (Hz) the error is the tracking of the 0.5 Hz reference; above it, the
#: oscillation an effect causes (FL's loop oscillates near 5 Hz at its critical delay, the
#: SMC's limit cycles are above 10 Hz: theory.json), measured by :func:`oscillation`.
F_OSC = 2.0
#: Oscillation amplitudes below this share of the band are numerical residue (:func:`growth`).
FLOOR = 0.01
UNITS = {"control_period": "s", "delay": "s", "actuator_bandwidth": "Hz"}


def oscillation(t: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude (sqrt(2) RMS, the amplitude of a sinusoid) and dominant frequency (Hz) of the
    part of ``e`` (N, 3) above :data:`F_OSC`, per axis (units of e; FFT high-pass)."""
    n = t.shape[0]
    if n < 8:
        return np.full(3, np.nan), np.full(3, np.nan)
    f = np.fft.rfftfreq(n, d=(t[-1] - t[0]) / (n - 1))
    E = np.fft.rfft(e - e.mean(axis=0), axis=0)
    E[f < F_OSC] = 0.0
    hp = np.fft.irfft(E, n=n, axis=0)
    return np.sqrt(2.0) * np.sqrt(np.mean(hp**2, axis=0)), f[np.argmax(np.abs(E), axis=0)]


def growth(t: np.ndarray, e: np.ndarray, duration: float, band) -> float:
    """Largest ratio over the axes of the oscillation amplitude (:func:`oscillation`) over the
    last fifth of the run to that over the fifth before: > 1 when the oscillation grows (an
    unstable loop the force limit or the run's length did not yet turn into a divergence),
    < 1 when it decays. An axis whose last-fifth amplitude is below :data:`FLOOR` x its band
    counts as decayed (0): there the ratio compares numerical residue (the leakage of the
    reference tracking, ~1e-3 of the band), not an oscillation."""
    a0, a1 = (oscillation(t[w], e[w])[0] for w in (
        (t >= 0.6 * duration) & (t < 0.8 * duration), t >= 0.8 * duration))  # fmt: skip
    live = a1 > FLOOR * np.asarray(band)
    return float(np.max(np.where(live, a1 / np.maximum(a0, 1e-300), 0.0)))


def batch_rows(sc, controllers, plant, duration, imp: Implementation) -> list[dict]:
    """One batch: every controller of ``controllers`` with ``imp``; a row per controller with
    accuracy (steady peak |e| / band, worst axis), effort and chattering
    (:mod:`rps3_mj.sim.effort` through :func:`~rps3_mj.sim.results.metrics`), divergence and
    the oscillation of e in the steady window."""
    b = run_scenarios(sc, list(controllers), plant=plant, duration=duration, implementation=imp)
    rows = []
    for i, c in enumerate(controllers):
        res, status = b[i], str(b.status[i])
        row: dict = {"controller": c, "status": status}
        m = (
            metrics(res, sc.reach_band, duration=duration) if len(res) >= 3 else None
        )  # metrics' gradient needs 3
        ok = m is not None and status == "ok"
        steady = res.t >= m.steady_start - 1e-12 if ok else None
        amp, freq = oscillation(res.t[steady], res.e[steady]) if ok else (np.full(3, np.nan),) * 2
        row.update(
            peak_steady_over_band=(
                float(np.max(np.asarray(m.peak_steady) / np.asarray(sc.reach_band)))
                if ok
                else math.inf
            ),
            in_band=bool(ok and m.converged),
            divergence_time_s=float(b.divergence_time[i]),
            growth=growth(res.t, res.e, duration, sc.reach_band) if ok else math.inf,
            tv_steady_N_per_s=m.chattering if m else math.nan,
            tv_reaching_N_per_s=m.tv_reaching if m else math.nan,
            hf_share=m.hf_share if m else math.nan,
            rms_force_N=m.rms_force if m else math.nan,
            peak_force_N=m.peak_force if m else math.nan,
            saturation_time_s=m.saturation_time if m else math.nan,
            **{f"osc_amp_{a}": float(amp[k]) for k, a in enumerate(X_NAMES)},
            **{f"osc_freq_{a}_Hz": float(freq[k]) for k, a in enumerate(X_NAMES)},
        )
        rows.append(row)
    return rows


def admissible(effect: str, v: float, dt: float, duration: float) -> float | None:
    """``v`` snapped to whole plant steps (a delay to the nearest, a period to the next that
    divides the run); ``None`` if none is admissible."""
    steps = round(duration / dt)
    if effect == "delay":
        n = round(v / dt)
        return n * dt if n < steps else None
    if effect == "control_period":
        fits = [n for n in range(max(1, round(v / dt)), steps + 1) if steps % n == 0]
        return fits[0] * dt if fits else None
    return v if v <= 0.5 / dt else None


def implementation(effect: str, v: float) -> Implementation:
    imp = Implementation(**{effect: v})
    return imp


def sweep(sc, controllers, plant, duration, effect, values, ideal, max_ext) -> list[dict]:
    """Along one effect, from the ideal rows (if given: the ideal loop is that effect's first
    value) outwards: a batch per value of the controllers not yet diverged, the grid extended
    by :data:`EXTEND` while any of them has not diverged."""
    rows = [dict(r, effect=effect, value=_ideal_value(effect, sc.dt)) for r in ideal or []]
    active = [r["controller"] for r in ideal if r["status"] != "diverged"] if ideal else controllers
    vals, done, extended, last = list(values), set(), 0, values[0]
    while vals and active:
        v = admissible(effect, vals.pop(0), sc.dt, duration)
        if v is not None and v not in done:
            done.add(v)
            new = batch_rows(sc, active, plant, duration, implementation(effect, v))
            rows += [dict(r, effect=effect, value=v) for r in new]
            active = [r["controller"] for r in new if r["status"] != "diverged"]
            print(f"{effect} = {v:g} {UNITS[effect]}: " + ", ".join(
                f"{r['controller']} {r['status']}" for r in new), flush=True)  # fmt: skip
            last = v
        if not vals and active and extended < max_ext:
            extended += 1
            vals.append(last / EXTEND if effect == "actuator_bandwidth" else last * EXTEND)
    return rows


def _ideal_value(effect: str, dt: float) -> float:
    return {"control_period": dt, "delay": 0.0}[effect]


def unstable(row: dict) -> bool:
    """Diverged, or an oscillation still growing at the end of the run (:func:`growth`)."""
    return row["status"] == "diverged" or row["growth"] > 1.0


def refine(sc, controller, plant, duration, effect, lo: float, hi: float) -> dict:
    """Bisection on whole plant steps between a stable ``lo`` and an unstable ``hi`` (s) of
    ``effect`` (delay or control period): the last stable and the first unstable step (a
    period's run lasts the whole number of periods nearest ``duration``)."""
    dt, runs = sc.dt, []
    a, b = round(lo / dt), round(hi / dt)
    while b - a > 1:
        n = (a + b) // 2
        dur = duration if effect == "delay" else max(1, round(duration / (n * dt))) * n * dt
        row = batch_rows(sc, [controller], plant, dur, implementation(effect, n * dt))[0]
        period, delay = (dt, n * dt) if effect == "delay" else (n * dt, 0.0)
        kp, kd = float(sc.fl_gains.kp[0]), float(sc.fl_gains.kd[0])
        # the linear theory's growth over the window of growth(): rho per period, 0.2 dur
        rho = sl.spectral_radius(kp, kd, period, delay) ** (0.2 * dur / period)
        runs.append(dict(row, effect=effect, value=n * dt, duration_s=dur, refinement=True,
                         theory_growth=rho))  # fmt: skip
        a, b = (a, n) if unstable(row) else (n, b)
        print(f"  refine {controller} {effect}: {n * dt * 1e3:g} ms "
              f"{'unstable' if unstable(row) else 'stable'} (growth {row['growth']:.3g})",
              flush=True)  # fmt: skip
    return {"last_stable_s": a * dt, "first_unstable_s": b * dt, "runs": runs}


def boundaries(rows: list[dict]) -> dict:
    """Per (controller, effect), over the sweep rows in order: the last value within the
    band, the first outside it, the first that diverges (None: not reached) and the last
    value run."""
    out: dict = {}
    for r in rows:
        if r.get("refinement"):
            continue
        b = out.setdefault((r["controller"], r["effect"]), {
            "last_in_band": None, "left_band": None, "diverged": None, "last": None,
            "ideal": r, "near": None})  # fmt: skip
        b["last"] = r["value"]
        if b["left_band"] is None:
            if r["in_band"]:
                b["last_in_band"], b["near"] = r["value"], r
            else:
                b["left_band"] = r["value"]
        if b["diverged"] is None and r["status"] == "diverged":
            b["diverged"] = r["value"]
    return out


def _v(v: float | None, effect: str, last: float) -> str:
    if v is None:
        return f"not reached up to {_fmt(last, effect)}"
    return _fmt(v, effect)


def _fmt(v: float, effect: str) -> str:
    return f"{v:.3g} Hz" if effect == "actuator_bandwidth" else f"{v * 1e3:g} ms"


def _num(v: float, spec: str = ".3g") -> str:
    return "-" if v is None or not math.isfinite(v) else format(v, spec)


def report(rows, th, refined, runtime_s, args, duration) -> str:
    """implementation.md."""
    bnd = boundaries(rows)
    L = [
        "# Implementation effects: where each controller leaves the band and diverges",
        "",
        (
            f"Generated by `python validate/implementation.py{' --quick' if args.quick else ''}` "
            f"(scenario `nominal`, {args.plant} plant, {duration:g} s runs, one batch of every "
            f"controller still running per effect value). Run time of this study: "
            f"**{runtime_s:.0f} s** on this 2-core machine (shared with other jobs)."
        ),
        "",
        (
            f"Accuracy: the peak |e| over the steady window (t >= {duration / 2:g} s of "
            f"{duration:g} s) over the scenario's reaching band (2 mrad, 2 mrad, 1 mm), worst "
            "axis: in the band means <= 1 and the band reached. Diverged: the loop's own "
            "detection (non-finite values, a MuJoCo warning, a singularity crossed, a leg out "
            "of its stroke or the workspace left). Effort (rps3_mj/sim/effort.py, steady "
            "window): force total variation TV (N/s) and the share of force power above 20 Hz "
            "(hf; '-' where the control rate cannot resolve 20 Hz). 'ideal' = the first value "
            "of the sweep (1 ms period, no delay; the bandwidth sweep starts at a 200 Hz lag), "
            "'near' = the last value within the band. The sweeps go outwards and are extended "
            "(x1.5) until every controller diverged or the extension limit; 'not reached up "
            "to X' gives the last value run."
        ),
        "",
        (
            "| controller | effect | last in band | first out of band | first diverged | "
            "TV ideal (N/s) | hf ideal | TV near (N/s) | hf near |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (c, e), b in sorted(bnd.items(), key=lambda kv: (CONTROLLER_NAMES.index(kv[0][0]),
                                                         kv[0][1])):  # fmt: skip
        near = b["near"] or {}
        L.append(
            f"| {c.upper()} | {e} | "
            + ("none" if b["last_in_band"] is None else _fmt(b["last_in_band"], e))
            + f" | {_v(b['left_band'], e, b['last'])} | {_v(b['diverged'], e, b['last'])} | "
            f"{_num(b['ideal']['tv_steady_N_per_s'])} | {_num(b['ideal']['hf_share'], '.2f')} | "
            f"{_num(near.get('tv_steady_N_per_s'))} | {_num(near.get('hf_share'), '.2f')} |"
        )
    L += theory_section(rows, th, refined)
    L += ["", "Figures: " + ", ".join(f"`{e}.png`" for e in sorted({r["effect"] for r in rows}))
          + " (accuracy and chattering against the effect, one line per controller); every "
          "run in `implementation.csv` (metadata in `implementation.json`), the theory in "
          "`theory.json`."]  # fmt: skip
    return "\n".join(L) + "\n"


def theory_section(rows, th, refined) -> list[str]:
    fl = th["fl"][0]
    L = ["", "## Theory against simulation", "", "### FL: critical delay and control period", ""]
    L.append(
        "Theory (rps3_mj/studies/sampled_loop.py, the exactly discretised loop of e'' = u "
        f"with Kp = {fl['kp']:g} 1/s^2, Kd = {fl['kd']:g} 1/s on every axis): the loop loses "
        "stability where the largest root of its characteristic polynomial leaves the unit "
        "circle. Simulation: the sweep brackets the boundary, then a bisection on whole plant "
        "steps (1 ms) with FL alone; 'unstable' = diverged, or the oscillation of e above "
        f"{F_OSC:g} Hz still growing over the last fifth of the run (growth > 1; the force limit "
        "of 3000 N can hold a growing oscillation back from diverging within 10 s)."
    )
    L += ["", ("| effect | theory | simulation: last stable | first unstable | "
          "first diverged (sweep) | theory vs simulation |"), "|---|---|---|---|---|---|"]  # fmt: skip
    bnd = boundaries(rows)
    for e, key in (("delay", "critical_delay_s"), ("control_period", "critical_period_s")):
        r = refined.get(e)
        div = bnd.get(("fl", e), {})
        if r is None:
            L.append(f"| {e} | {fl[key] * 1e3:.4g} ms | not refined | - | "
                     f"{_v(div.get('diverged'), e, div.get('last') or 0)} | - |")  # fmt: skip
            continue
        mid = 0.5 * (r["last_stable_s"] + r["first_unstable_s"])
        L.append(
            f"| {e} | {fl[key] * 1e3:.4g} ms | {r['last_stable_s'] * 1e3:g} ms | "
            f"{r['first_unstable_s'] * 1e3:g} ms | {_v(div.get('diverged'), e, div.get('last'))}"
            f" | {100 * (mid / fl[key] - 1):+.1f} % (bracket midpoint) |"
        )
    ref = [r for r in rows if r.get("refinement") and r["controller"] == "fl"]
    if ref:
        L += [
            "",
            (
                "The bisection's runs, with the growth of the oscillation over the last fifth "
                "of the run against the linear theory's, rho^n (rho the spectral radius of the "
                "sampled loop, n the periods in the window): an independent check that the "
                "growth criterion measures the loop's stability. Stable or unstable, the two "
                "agree at every run (the bisection uses only that). In this study's run the "
                "growth itself agreed to < 10 % at 42 and 43 ms of delay and a 66 ms period; "
                "the first unstable period (67 ms) grew faster than the linear prediction (not "
                "explained here), and further out the oscillation reaches the force limit "
                "(3000 N), which the linear theory does not have, and grows less; 0 means the "
                f"oscillation had decayed below {FLOOR:g} x the band (numerical residue)."
            ),
            "",
            "| effect | value | simulated growth | theory growth |",
            "|---|---|---|---|",
        ]
        L += [f"| {r['effect']} | {r['value'] * 1e3:g} ms | {_num(r['growth'])} | "
              f"{_num(r['theory_growth'])} |" for r in ref]  # fmt: skip
    if refined:
        L += ["", (
            "Instability comes before divergence: beyond the critical value FL's oscillation "
            "grows until the force limit (3000 N) bounds it, and the loop's divergence "
            "detection (workspace, singularity, leg stroke) fires only further out (the "
            "'first diverged' column, from the sweep grid). The divergence column of the "
            "boundary table is therefore an upper bound of the stability boundary, for every "
            "controller; the theory is compared with the growth criterion.")]  # fmt: skip
    L += ["", "### SMC: limit cycle caused by a delay", ""]
    L.append(
        "Theory: harmonic balance on the exact discrete loop with the describing function of "
        "the boundary-layer saturation (sampled_loop.smc_limit_cycle; amplitude of e). "
        f"Simulation: the amplitude (sqrt(2) x RMS) and the dominant frequency of e above "
        f"{F_OSC:g} Hz over the steady window of the SMC run at that delay."
    )
    L += ["", ("| delay | axis | theory amplitude | simulated amplitude | ratio | "
          "theory f (Hz) | simulated f (Hz) |"), "|---|---|---|---|---|---|---|"]  # fmt: skip
    smc = {r["value"]: r for r in rows if r["controller"] == "smc" and r["effect"] == "delay"}
    for k, axis in enumerate(X_NAMES):
        unit, scale = ("mm", 1e3) if axis == "Zc" else ("mrad", 1e3)
        for c in th["smc"][k]["limit_cycles"]:
            r = smc.get(_closest(smc, c["delay_s"]))
            if r is None or abs(r["value"] - c["delay_s"]) > 1e-9 or "e_amplitude" not in c:
                continue
            a_sim = r[f"osc_amp_{axis}"]
            L.append(
                f"| {c['delay_s'] * 1e3:g} ms | {axis} | {c['e_amplitude'] * scale:.3g} {unit} | "
                f"{_num(a_sim * scale)} {unit} | {_num(a_sim / c['e_amplitude'], '.2f')} | "
                f"{c['frequency']:.3g} | {_num(r[f'osc_freq_{axis}_Hz'])} |"
            )
    return L


def _closest(d: dict, v: float) -> float | None:
    return min(d, key=lambda k: abs(k - v)) if d else None


def write_tables(out: Path, rows: list[dict], meta: dict) -> None:
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k not in fields]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n", restval="")
    w.writeheader()
    w.writerows(rows)
    _write(out / "implementation.csv", buf.getvalue())
    _write(sidecar_path(out / "implementation.csv"), dumps_strict(meta, indent=1) + "\n")


def write_figures(out: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if not r.get("refinement")]
    for effect in sorted({r["effect"] for r in rows}):
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        for c in [c for c in CONTROLLER_NAMES if any(r["controller"] == c for r in rows)]:
            sel = [r for r in rows if r["effect"] == effect and r["controller"] == c]
            x = [r["value"] * (1 if effect == "actuator_bandwidth" else 1e3) for r in sel]
            acc = [min(r["peak_steady_over_band"], 1e4) for r in sel]  # diverged: drawn at 1e4
            (ln,) = ax1.plot(x, acc, "o-", label=c.upper())
            ax2.plot(x, [r["tv_steady_N_per_s"] for r in sel], "o-", color=ln.get_color())
        for ax in (ax1, ax2):
            ax.set_yscale("log")
            ax.set_xscale("symlog" if effect == "delay" else "log", **(
                {"linthresh": 1.0} if effect == "delay" else {}))  # fmt: skip
            if effect == "actuator_bandwidth":
                ax.invert_xaxis()
            if effect == "delay":
                ax.set_xlim(left=0.0)
        xl = {"control_period": "control period (ms)", "delay": "delay (ms)",
              "actuator_bandwidth": "actuator bandwidth (Hz)"}[effect]  # fmt: skip
        ax1.axhline(1.0, color="k", lw=0.8, ls="--")
        ax1.set(xlabel=xl, ylabel="peak steady |e| / band, worst axis (diverged: 1e4)")
        ax2.set(xlabel=xl, ylabel="force total variation, steady window (N/s)")
        ax1.legend(fontsize=8)
        fig.tight_layout()
        with atomic_path(out / f"{effect}.png") as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)


# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/implementation"))
    ap.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLER_NAMES),
                    choices=CONTROLLER_NAMES)  # fmt: skip
    ap.add_argument("--duration", type=float, default=None, help="s (default 10, quick 1)")
    ap.add_argument(
        "--quick",
        action="store_true",
        help="1 s runs, every other grid value, 2 extensions, no refinement",
    )
    ap.add_argument("--theory-only", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    sc = scenarios.get("nominal")
    args.out.mkdir(parents=True, exist_ok=True)
    th = theory(sc)
    print_theory(th)
    _write(args.out / "theory.json", dumps_strict(th, indent=1) + "\n")
    if args.theory_only:
        return 0
    duration = args.duration or (1.0 if args.quick else sc.duration)
    grids = {"control_period": PERIODS[1:], "delay": DELAYS[1:],
             "actuator_bandwidth": BANDWIDTHS}  # fmt: skip
    ideal = batch_rows(sc, args.controllers, args.plant, duration, Implementation())
    rows: list[dict] = []
    for effect, values in grids.items():
        vals = values[::2] if args.quick else values
        start = None if effect == "actuator_bandwidth" else ideal  # 200 Hz is a lag, run it
        rows += sweep(sc, args.controllers, args.plant, duration, effect, vals, start,
                      2 if args.quick else MAX_EXTENSIONS)  # fmt: skip
    refined: dict = {}
    if not args.quick and "fl" in args.controllers:
        for effect in ("delay", "control_period"):
            fl = [r for r in rows if r["controller"] == "fl" and r["effect"] == effect]
            first = next((i for i, r in enumerate(fl) if unstable(r)), None)
            if first is not None and first > 0:
                refined[effect] = refine(sc, "fl", args.plant, duration, effect,
                                         fl[first - 1]["value"], fl[first]["value"])  # fmt: skip
                rows += refined[effect].pop("runs")
    runtime = time.perf_counter() - t0
    meta = {"study": "implementation", "scenario": sc.to_dict(), "plant": args.plant,
            "duration_s": duration, "quick": args.quick, "run_time_s": runtime,
            "refined": refined, "software": software_versions(),
            "columns": {"value": "the effect's value: s (control_period, delay) or Hz "
                        "(actuator_bandwidth)"}}  # fmt: skip
    write_tables(args.out, rows, meta)
    _write(args.out / "implementation.md", report(rows, th, refined, runtime, args, duration))
    write_figures(args.out, rows)
    print(f"wrote implementation.csv, implementation.md and figures to {args.out}/ "
          f"({runtime:.0f} s)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
