"""The fair-comparison procedure of the controllers (issue 19): one parametrisation per
controller (``FAMILIES``: a bandwidth ``omega`` and at most one shape parameter), one cost
(:func:`cost`: RMS task error after the transient + a weight x force total variation +
saturation and peak-force penalties), the tuning (:func:`tune`, scipy's bounded Nelder-Mead,
each candidate one batched :func:`rps3_mj.sim.batch.simulate_batch` call) and the held-out
Monte-Carlo draws (:func:`draws`). ``validate/controllers.py`` runs the study with them and
writes ``docs/controllers/``.

SI units unless a name says otherwise; errors in mrad, mrad, mm where :data:`SCALE` applies.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize

from rps3_mj.control.controllers import FLGains, SMCGains
from rps3_mj.control.integral_action import FLIGains, SMCIGains
from rps3_mj.control.pid import PIDGains
from rps3_mj.control.super_twisting import STA_RATE_BOUND, STAGains
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.effort import rms_force, saturation_time, total_variation_rate
from rps3_mj.sim.scenario import Disturbance, DisturbanceKind, Scenario
from rps3_mj.studies import scenarios
from rps3_mj.studies.robustness.builtin import TABLE1

__all__ = [
    "DIVERGED_COST",
    "DRAWS_TEXT",
    "FAMILIES",
    "HELD_OUT_S",
    "RATE_NOISE_RATIO",
    "SCALE",
    "SETTLE_S",
    "STEADY_S",
    "SUCCESS_BAND",
    "TRAINING",
    "UNITS",
    "W_PEAK",
    "W_SATURATION",
    "W_TV",
    "Family",
    "RunMetrics",
    "cost",
    "draws",
    "gains_dict",
    "run_metrics",
    "simulate_runs",
    "tune",
]

#: display / cost scale per axis: rad -> mrad, rad -> mrad, m -> mm
SCALE = np.array([1e3, 1e3, 1e3])
UNITS = ("mrad", "mrad", "mm")
TRAINING = ("nominal", "step", "sine", "uncertain")
#: The error window starts after the initial transient from the scenarios' large off-track
#: (0.1 rad, 0.1 rad, 5 cm; ~4 time constants of the default 15 1/s poles): the cost measures
#: tracking and disturbance rejection, the reaching phase enters through force and smoothness.
SETTLE_S = 1.0
#: Weight of the force total variation in the cost (mrad-or-mm per N/s): 1,000 N/s of force
#: travel costs as much as 1 mrad / 1 mm of RMS error. The paper-gain FL moves its forces by
#: ~1e2-1e3 N/s on the training runs and a chattering law by 1e4-1e6 N/s, so the term is
#: negligible for a smooth law and dominant for a chattering one.
W_TV = 1e-3
#: Cost of saturating: per unit fraction of the run any leg spends at the force limit (a
#: saturated law is outside its design; 1 % of the time costs 10 mrad).
W_SATURATION = 1e3
#: Cost of a peak ``|F|`` beyond the actuator limit, per unit relative excess (the training runs
#: have no force limit on the plant, so the excess is measured, not clipped: 1 % over the
#: 3000 N limit costs 10 mrad, more than any law's whole error, so the tuned peak stays within
#: the limit). The held-out runs clip at the limit and pay W_SATURATION instead.
W_PEAK = 1e3
#: Cost of a diverged or infeasible run (any candidate with one is worse than every other).
DIVERGED_COST = 1e6
#: Success band on the TRUE error over the last STEADY_S of a held-out run: the scenarios'
#: reaching band (2 mrad, 2 mrad, 1 mm) on every axis, peak ``|e|``.
SUCCESS_BAND = np.asarray(scenarios.REACH_BAND)
STEADY_S = 2.0
#: Length of a held-out run (s): disturbance onsets are drawn in [1, 3] s, so at least 3 s of
#: every run are under the disturbance and the last STEADY_S are well after its onset.
HELD_OUT_S = 6.0
RATE_NOISE_RATIO = 10.0  # rate-noise std / pose-noise std (1/s), see draws()
DRAWS_TEXT = (
    "the controller's model with R, r, m_p and the inertias (one factor) each off by a uniform "
    "relative error within +-Table 1's deviation (12.5 %, 16.7 %, 10 %, 10 %); a step or a sine "
    "(p = 1/2) leg-force disturbance of amplitude U(0, 100) N, onset U(1, 3) s, frequency "
    "U(0.5, 2) Hz, leg weights U(0.75, 1.25) each (up to 125 N on a leg: from ~150 N the SMC's "
    "eps = 10 m/s^2 no longer exceeds the matched bound and the law refuses to be built); "
    "white Gaussian pose-sensor noise, std "
    "log-uniform in [1e-5, 3e-4] (rad, rad, m) per draw, rate noise 10x that (rad/s, m/s). "
    "The training runs have none of these (exact model or Table 1's corner, 100 N on equal "
    "legs at 2 s, no noise)."
)


# --------------------------------------------------------------------------------------------
# the parametrisations
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Family:
    """A controller's tuning parametrisation.

    Attributes:
        controller: the controller name (:data:`rps3_mj.sim.scenario.CONTROLLER_NAMES`).
        names: the parameter names, ``omega`` (1/s) first.
        default: the parameters that give the module's default gains.
        bounds: (low, high) per parameter (the optimiser works in their logarithms).
        gains: parameters -> the controller's gains record.
        rule: how the gains follow from the parameters (for the report).
    """

    controller: str
    names: tuple[str, ...]
    default: tuple[float, ...]
    bounds: tuple[tuple[float, float], ...]
    gains: Callable[[Sequence[float]], Any]
    rule: str


_OMEGA = (3.0, 120.0)  # 1/s: from well below the paper's 15 to ~1/8 of the 1 kHz control rate
_SMC_EPS = (8.0, 8.0, 10.0)  # the paper run's switching gain (above the matched bound f_m)
FAMILIES = {
    "fl": Family(
        "fl",
        ("omega",),
        (15.0,),
        (_OMEGA,),
        lambda p: FLGains.critically_damped(p[0]),
        "Kp = omega^2, Kd = 2 omega (double pole at -omega)",
    ),
    "fli": Family(
        "fli",
        ("omega",),
        (15.0,),
        (_OMEGA,),
        lambda p: FLIGains.triple_pole(p[0]),
        "Kp = 3 omega^2, Kd = 3 omega, Ki = omega^3 (triple pole at -omega)",
    ),
    "pid": Family(
        "pid",
        ("omega",),
        (15.0,),
        (_OMEGA,),
        lambda p: PIDGains.triple_pole(32.0, p[0]),
        "leg triple pole at -omega on m = 32 kg: Kp = 3 m omega^2, Kd = 3 m omega, Ki = m omega^3",
    ),
    "smc": Family(
        "smc",
        ("omega", "boundary"),
        (15.0, 0.02),
        (_OMEGA, (0.002, 0.5)),
        lambda p: SMCGains(gamma=p[0], eta=2.0, beta=2.0 * p[0], eps=_SMC_EPS, boundary=p[1]),
        "gamma = omega, beta = eta gamma = 2 omega, eta = 2, eps = (8, 8, 10), "
        "boundary layer Phi (rad/s, rad/s, m/s)",
    ),
    "smc_i": Family(
        "smc_i",
        ("omega", "boundary"),
        (15.0, 0.02),
        (_OMEGA, (0.002, 0.5)),
        lambda p: SMCIGains(lam=p[0], eta=2.0, eps=_SMC_EPS, boundary=p[1]),
        "lambda = omega, eta = 2, eps = (8, 8, 10), boundary layer Phi",
    ),
    "sta": Family(
        "sta",
        ("omega", "rate"),
        (15.0, STA_RATE_BOUND),
        (_OMEGA, (2.0, 2000.0)),
        lambda p: STAGains.for_perturbation_rate(p[0], p[1]),
        "gamma = omega, k2 = 2 L, k1 = sqrt(12 L) (Levant's condition for |f'| <= L)",
    ),
}


# --------------------------------------------------------------------------------------------
# the cost
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunMetrics:
    """Per-run metrics of a batch (arrays over runs; errors on the TRUE state).

    Attributes:
        ok: (B,) the run finished.
        rms: (B, 3) RMS error after SETTLE_S (rad, rad, m); peak: (B, 3) peak ``|e|`` there.
        steady: (B, 3) mean error over the last STEADY_S (the steady offset).
        steady_peak: (B, 3) peak ``|e|`` over the last STEADY_S.
        peak_force, rms_force: (B,) N; tv: (B,) force total variation (N/s);
        saturated: (B,) fraction of the run at the force limit.
        excess: (B,) ``max(0, peak |F| / limit - 1)`` (0 on a plant that clips at the limit).
        cost: (B,) :func:`cost` of each run alone.
    """

    ok: np.ndarray
    rms: np.ndarray
    peak: np.ndarray
    steady: np.ndarray
    steady_peak: np.ndarray
    peak_force: np.ndarray
    rms_force: np.ndarray
    tv: np.ndarray
    saturated: np.ndarray
    excess: np.ndarray
    cost: np.ndarray


def run_metrics(batch: Any, force_limit: float) -> RunMetrics:
    """:class:`RunMetrics` of a :class:`~rps3_mj.sim.batch.BatchResult`."""
    t = batch.t
    e = batch.arrays["x"] - batch.arrays["x_ref"]  # true error (the recorded x is the plant's)
    F = batch.arrays["F"]
    ok = batch.status == "ok"
    win, last = t >= SETTLE_S - 1e-12, t >= t[-1] - STEADY_S - 1e-12
    B = len(batch)
    nan3 = np.full((B, 3), np.nan)
    rms, peak, steady, steady_peak = nan3.copy(), nan3.copy(), nan3.copy(), nan3.copy()
    pf, rf, tv, sat = (np.full(B, np.nan) for _ in range(4))
    for i in np.flatnonzero(ok):
        rms[i] = np.sqrt(np.mean(e[i, win] ** 2, axis=0))
        peak[i] = np.max(np.abs(e[i, win]), axis=0)
        steady[i] = np.mean(e[i, last], axis=0)
        steady_peak[i] = np.max(np.abs(e[i, last]), axis=0)
        pf[i] = np.max(np.abs(F[i]))
        rf[i] = rms_force(F[i])
        tv[i] = total_variation_rate(t, F[i])
        sat[i] = saturation_time(t, F[i], force_limit) / (t[-1] - t[0])
    excess = np.maximum(pf / force_limit - 1.0, 0.0)
    err = np.sqrt(np.mean((rms * SCALE) ** 2, axis=1))  # mrad / mm, RMS over the axes
    cost_i = np.where(ok, err + W_TV * tv + W_SATURATION * sat + W_PEAK * excess, DIVERGED_COST)
    return RunMetrics(ok, rms, peak, steady, steady_peak, pf, rf, tv, sat, excess, cost_i)


def cost(m: RunMetrics) -> float:
    """The tuning cost of a batch of runs (mrad / mm): the RMS over runs and axes of the error
    after SETTLE_S (per-axis mrad, mrad, mm) + W_TV x the mean force total variation (N/s) +
    W_SATURATION x the mean fraction of time at the force limit + W_PEAK x the largest relative
    excess of peak ``|F|`` over the limit; DIVERGED_COST if any run did not finish. On one run it
    equals ``RunMetrics.cost``."""
    if not np.all(m.ok):
        return DIVERGED_COST
    err = math.sqrt(float(np.mean((m.rms * SCALE) ** 2)))
    return (
        err
        + W_TV * float(np.mean(m.tv))
        + W_SATURATION * float(np.mean(m.saturated))
        + W_PEAK * float(np.max(m.excess))
    )


# --------------------------------------------------------------------------------------------
# tuning
# --------------------------------------------------------------------------------------------
def simulate_runs(
    name: str,
    gains: Any,
    cases: Sequence[Scenario],
    *,
    duration: float,
    plant: str = "analytic",
    disturbances: Sequence[Disturbance] | None = None,
    noise: np.ndarray | None = None,
    plant_limit: float | None = scenarios.FORCE_LIMIT,
) -> Any:
    """One batched simulate_batch call: controller ``name`` with ``gains`` on every case; the
    plant clips the forces at ``plant_limit`` (N; None: unlimited, the controllers keep the
    scenario's limit for their anti-windup)."""
    return simulate_batch(
        [s.controller(name, gains) for s in cases],
        [s.reference for s in cases],
        x0=np.array([s.x0 for s in cases]),
        duration=duration,
        plant_params=[s.plant_params for s in cases],
        disturbance=list(disturbances) if disturbances else [s.disturbance for s in cases],
        force_limit=plant_limit,
        plant=plant,
        record=["x", "x_ref", "F"],
        sensor_noise=noise,
    )


def _gains_or_none(family: Family, p: Sequence[float]) -> Any:
    """The gains for ``p``, or None where the record refuses them (a constraint of its law)."""
    try:
        return family.gains(p)
    except ValueError:
        return None


def gains_dict(gains: Any) -> dict:
    """A gains record as a JSON-ready dict (its ``to_dict`` where it has one)."""
    if hasattr(gains, "to_dict"):
        return gains.to_dict()
    return {f.name: getattr(gains, f.name) for f in dataclasses.fields(gains)}


def tune(family: Family, cases: Sequence[Scenario], *, duration: float, budget: int) -> dict:
    """Minimise :func:`cost` over ``cases`` for ``family`` (bounded Nelder-Mead in log space
    from the defaults, at most ``budget`` evaluations, each ONE batched call)."""
    lo = np.log([b[0] for b in family.bounds])
    hi = np.log([b[1] for b in family.bounds])
    seen: dict[tuple[float, ...], float] = {}
    t0 = time.perf_counter()

    def f(z: np.ndarray) -> float:
        p = tuple(float(v) for v in np.exp(np.clip(z, lo, hi)))
        key = tuple(round(v, 12) for v in p)
        if key in seen:
            return seen[key]
        g = _gains_or_none(family, p)
        if g is None:
            seen[key] = DIVERGED_COST
        else:
            runs = simulate_runs(family.controller, g, cases, duration=duration, plant_limit=None)
            seen[key] = cost(run_metrics(runs, scenarios.FORCE_LIMIT))
        return seen[key]

    z0 = np.log(family.default)
    default_cost = f(z0)
    # initial simplex: +-0.3 in log (x1.35) per parameter, inside the bounds
    simplex = [z0] + [z0 + 0.3 * np.eye(len(z0))[k] for k in range(len(z0))]
    res = optimize.minimize(
        f,
        z0,
        method="Nelder-Mead",
        bounds=list(zip(lo, hi, strict=True)),
        options={
            "maxfev": max(budget - 1, 1),
            "initial_simplex": np.clip(simplex, lo, hi),
            "xatol": 0.01,  # 1 % in every parameter: below the run-to-run effect of a draw
            "fatol": 1e-3,  # mrad / mm
        },
    )
    best = min(seen, key=seen.__getitem__)
    return {
        "controller": family.controller,
        "parameters": dict(zip(family.names, best, strict=True)),
        "default_parameters": dict(zip(family.names, family.default, strict=True)),
        "rule": family.rule,
        "gains": gains_dict(family.gains(best)),
        "default_gains": gains_dict(family.gains(family.default)),
        "cost": seen[tuple(best)],
        "default_cost": default_cost,
        "evaluations": len(seen),
        "runs": len(seen) * len(cases),
        "optimizer_message": str(res.message),
        "seconds": time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------------------------
# the held-out draws
# --------------------------------------------------------------------------------------------
def draws(
    n: int, seed: int, duration: float
) -> tuple[list[Scenario], list[Disturbance], np.ndarray]:
    """``n`` held-out draws ``DRAWS_TEXT`` describes: the scenarios (their controller model), their
    disturbances and the sensor noise (n, N, 2, 3) of ``duration`` s (N samples; pose channel,
    then rate channel with RATE_NOISE_RATIO times the pose std)."""
    rng = np.random.default_rng(seed)
    base = scenarios.get("nominal")
    p0 = base.plant_params
    cases, dists = [], []
    steps = int(round(duration / base.control_dt)) + 1
    noise = np.empty((n, steps, 2, 3))
    for _ in range(n):
        u = rng.uniform(-1.0, 1.0, 4)
        dev = np.abs([TABLE1["R"], TABLE1["r"], TABLE1["m_p"], TABLE1["I"]])
        f = 1.0 + u * dev
        model = p0.replace(
            R=p0.R * f[0],
            r=p0.r * f[1],
            m_p=p0.m_p * f[2],
            Ixx=p0.Ixx * f[3],
            Iyy=p0.Iyy * f[3],
            Izz=p0.Izz * f[3],
        )
        kind = DisturbanceKind.STEP if rng.uniform() < 0.5 else DisturbanceKind.SINE
        # drawn in this order (the committed study's draws): amplitude, frequency, onset, legs
        amplitude = float(rng.uniform(0.0, 100.0))
        frequency = float(rng.uniform(0.5, 2.0)) if kind is DisturbanceKind.SINE else 0.0
        onset = float(rng.uniform(1.0, 3.0))
        w = rng.uniform(0.75, 1.25, 3)
        d = Disturbance(
            kind,
            amplitude=amplitude,
            frequency=frequency,
            onset=onset,
            channel=(float(w[0]), float(w[1]), float(w[2])),
        )
        cases.append(dataclasses.replace(base, controller_params=model, disturbance=d))
        dists.append(d)
    for i in range(n):
        sp = 10.0 ** rng.uniform(-5.0, math.log10(3e-4))
        noise[i, :, 0] = rng.normal(0.0, sp, (steps, 3))
        noise[i, :, 1] = rng.normal(0.0, RATE_NOISE_RATIO * sp, (steps, 3))
    return cases, dists, noise
