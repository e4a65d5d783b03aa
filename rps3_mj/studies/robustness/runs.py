"""Running one chunk of a study: draws -> closed-loop runs -> one summary row per run.

A chunk is the unit of work (one task on a worker) and of the store: run ids
``[k chunk, (k + 1) chunk)``, simulated together as one batch
(:func:`rps3_mj.sim.batch.simulate_batch`) per time grid. :func:`run_chunk` is a pure function of the spec and the chunk
index, so a chunk redone after a crash gives the same rows. Measurement noise goes into the
batch too (``sensor_noise``: per run the table of :func:`sensor_noise`, zeros for the
noise-free runs of the batch), with ``sensor="encoders"`` for the leg encoders.

Row columns (units in the names; angles in rad, Zc in m): ``run_id``, ``point``, ``sample``,
``controller``, ``status`` (``ok``/``diverged``/``infeasible``), ``reason``,
``divergence_time_s``, ``grid_<key>`` per grid key, every drawn value (see
:mod:`rps3_mj.studies.robustness.sampling`), then the metrics: ``rms_steady_<axis>``,
``peak_steady_<axis>``, ``mean_steady_<axis>`` (signed mean: the steady-state offset) over the
final ``steady_fraction`` of the run, ``reaching_time_<axis>_s``
(``|e|`` stays inside the band from then on; inf if it never does), ``reach_s`` (slowest axis),
``peak_force_N``, ``rms_force_N`` (over legs and samples), ``chattering_N_per_s`` (total
variation of F per second over the steady window, mean over legs), the effort measures of
:data:`EFFORT_COLUMNS` (force total variation per second over the reaching phase, the share of
the steady force power above 20 Hz, integral of F^2, actuator energy, time at the force limit:
:mod:`rps3_mj.sim.effort`), ``success`` (ok, reached
the band and stayed inside it over the steady window on every axis), ``smc_eps_margin``
(``min eps / f_m`` over the axes for the SMC under a disturbance, inf without one; empty for FL).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

from rps3_mj.control.controllers import (
    FeedbackLinearization,
    SlidingModeController,
    matched_perturbation_bound,
)
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.results import ARRAY_FIELDS, Result, metrics
from rps3_mj.studies.robustness.sampling import Draw, draw, noise_rng
from rps3_mj.studies.robustness.spec import PointSpec, StudySpec, steady_column

__all__ = ["EFFORT_COLUMNS", "METRIC_COLUMNS", "run_batch", "run_chunk", "run_one", "sensor_noise"]

#: Effort columns of a row -> the :class:`rps3_mj.sim.results.Metrics` attribute they hold
#: (definitions once: :mod:`rps3_mj.sim.effort` and the guide's page on effort).
EFFORT_COLUMNS = {
    "tv_reaching_N_per_s": "tv_reaching",
    "hf_share": "hf_share",
    "force_squared_integral_N2_s": "force_squared_integral",
    "actuator_energy_J": "actuator_energy",
    "saturation_time_s": "saturation_time",
}

#: Metric columns of a row, in order.
METRIC_COLUMNS = tuple(
    [steady_column(what, k) for what in ("rms", "peak", "mean") for k in range(3)]
    + [f"reaching_time_{a}_s" for a in X_NAMES]
    + ["reach_s", "peak_force_N", "rms_force_N", "chattering_N_per_s"]
    + list(EFFORT_COLUMNS)
    + ["success", "smc_eps_margin"]
)


_T = TypeVar("_T")


def _empty_metrics() -> dict:
    return {c: (False if c == "success" else math.nan) for c in METRIC_COLUMNS}


def _row_metrics(res: Result, point: PointSpec) -> dict:
    m = metrics(res, point.band, steady_fraction=point.steady_fraction)
    t, F = res.t, res.F
    steady = t >= t[0] + (1.0 - point.steady_fraction) * (t[-1] - t[0])
    Fs, ts = F[steady], t[steady]
    chat = (
        float(np.mean(np.sum(np.abs(np.diff(Fs, axis=0)), axis=0)) / (ts[-1] - ts[0]))
        if len(ts) >= 2
        else math.nan
    )
    per_axis = {"rms": m.rms_steady, "peak": m.peak_steady, "mean": np.mean(res.e[steady], axis=0)}
    out = {steady_column(what, k): float(v[k]) for what, v in per_axis.items() for k in range(3)}
    for a, v in zip(X_NAMES, m.reaching_time, strict=True):
        out[f"reaching_time_{a}_s"] = float(v)
    out["reach_s"] = float(max(m.reaching_time))
    out["peak_force_N"] = float(m.peak_force)
    out["rms_force_N"] = float(np.sqrt(np.mean(F**2)))
    out["chattering_N_per_s"] = chat
    for col, name in EFFORT_COLUMNS.items():
        out[col] = float(getattr(m, name))
    out["success"] = bool(
        math.isfinite(out["reach_s"])
        and all(p <= b for p, b in zip(m.peak_steady, point.band, strict=True))
    )
    return out


def _eps_margin(point: PointSpec, d: Draw) -> float:
    dist = d.disturbance
    if dist is None or dist.kind == "none" or dist.amplitude == 0.0:
        return math.inf
    sc = point.scenario
    t = np.linspace(0.0, point.duration, 201)
    r = sc.reference(t)
    fm = matched_perturbation_bound(_feasible(d.controller_params), r.x, r.xd, dist.peak)
    eps = np.asarray(point.smc_gains.eps)
    with np.errstate(divide="ignore"):
        return float(np.min(np.where(fm > 0.0, eps / np.maximum(fm, 1e-300), np.inf)))


def _noise_std(point: PointSpec) -> tuple[np.ndarray, np.ndarray]:
    """(position std, rate std), each (3,), of the point's sensor (pose: rad, rad, m and per
    second; encoders: m and m/s per leg)."""
    n = point.noise
    if point.sensor == "pose":
        std, rate = n["pose_std"], n["pose_rate_std"]
    else:
        std, rate = n["encoder_std"], n["encoder_rate_std"]
    return (
        np.broadcast_to(np.asarray(std, dtype=float), (3,)),
        np.broadcast_to(np.asarray(rate, dtype=float), (3,)),
    )


def _noisy(point: PointSpec) -> bool:
    """Does the run's sensor carry noise?"""
    std, rate = _noise_std(point)
    return bool(np.any(std > 0.0) or np.any(rate > 0.0))


def sensor_noise(point: PointSpec, *, seed: int, sample: int) -> np.ndarray | None:
    """The additive measurement noise of sample ``sample`` at ``point``, (N, 2, 3) with
    N = duration / control_dt + 1 (row k is added at t_k = k control_dt; ``[0]`` position,
    ``[1]`` rate channel of the point's sensor), or None without noise.

    It is ``std * z`` with ``z`` the (N, 2, 3) standard normals of
    :func:`~rps3_mj.studies.robustness.sampling.noise_rng` (seed, sample): the same numbers
    :class:`~rps3_mj.studies.robustness.sensing.NoisySensing` draws for that run, so the
    batched sweep reads what the run-by-run wrapper read."""
    if not _noisy(point):
        return None
    std, rate = _noise_std(point)
    samples = int(round(point.duration / point.scenario.control_dt)) + 1
    z = noise_rng(seed, sample).standard_normal((samples, 2, 3))
    z[:, 0] *= std
    z[:, 1] *= rate
    return z


def _controller(point: PointSpec, d: Draw, controller: str) -> Any:
    """The run's controller (its model is the draw's controller parameters)."""
    if controller == "fl":
        return FeedbackLinearization(_feasible(d.controller_params), point.fl_gains)
    if controller == "smc":
        return SlidingModeController(_feasible(d.controller_params), point.smc_gains)
    believed = dataclasses.replace(point.scenario, controller_params=_feasible(d.controller_params))
    return believed.controller(controller, point.law_gains.get(controller))


def _feasible(value: _T | None) -> _T:
    """A feasible draw's field (an infeasible draw has None there and is never simulated)."""
    if value is None:
        raise AssertionError("an infeasible draw reached the simulation")
    return value


def _run_result(batch: Any, b: int) -> Result:
    """Run b of a batch as a :class:`Result` over the batch's arrays (views; the fields that
    were not recorded are broadcast NaN, so a chunk's rows cost no copy of its samples)."""
    n = int(batch.samples[b])
    kw = {}
    for name, w in ARRAY_FIELDS.items():
        if name == "t":
            kw[name] = batch.t[:n]
        elif name in batch.arrays:
            kw[name] = batch.arrays[name][b, :n]
        else:
            kw[name] = np.broadcast_to(np.nan, (n, w) if w > 1 else (n,))
    return Result(metadata=batch.metadata[b], **kw)


def _first_line(msg: str | None) -> str:
    return (msg or "").splitlines()[0] if msg else ""


def run_batch(jobs: Sequence[tuple[PointSpec, Draw, str]], *, seed: int) -> list[dict]:
    """Simulate runs ``(point, draw, controller)`` as batches (one per time grid, plant,
    sensor and implementation record) with :func:`rps3_mj.sim.batch.simulate_batch`, measurement noise included
    (``sensor_noise``, drawn per run by :func:`sensor_noise`); returns each run's status and
    metric columns, in the order of ``jobs``."""
    outs: list[dict] = []
    groups: dict[tuple, list[int]] = {}
    for j, (point, d, controller) in enumerate(jobs):
        out = _empty_metrics()
        out.update(status="ok", reason="", divergence_time_s=math.nan)
        if not d.feasible:
            out.update(status="infeasible", reason=d.reason)
        elif controller == "smc":
            out["smc_eps_margin"] = _eps_margin(point, d)
        outs.append(out)
        if d.feasible:
            sc = point.scenario
            key = (point.plant_name, point.duration, sc.dt, sc.control_dt, point.sensor)
            groups.setdefault((*key, point.implementation), []).append(j)
    for (plant, duration, dt, control_dt, sensor, impl), idx in groups.items():
        x0s, ctrls, noises = [], [], []
        for j in idx:
            point, d, controller = jobs[j]
            x0s.append(point.scenario.reference(0.0).x + np.asarray(d.initial_offset))
            ctrls.append(_controller(point, d, controller))
            noises.append(sensor_noise(point, seed=seed, sample=d.sample))
        noise = None
        if any(n is not None for n in noises):
            n_samples = int(round(duration / control_dt)) + 1
            noise = np.zeros((len(idx), n_samples, 2, 3))
            for b, nb in enumerate(noises):
                if nb is not None:
                    noise[b] = nb
        del noises
        batch = simulate_batch(
            ctrls,
            [jobs[j][0].scenario.reference for j in idx],
            x0=np.array(x0s),
            xd0=np.zeros((len(idx), 3)),
            duration=duration,
            plant_params=[_feasible(jobs[j][1].plant_params) for j in idx],
            plant=plant,
            dt=dt,
            control_dt=control_dt,
            disturbance=[_feasible(jobs[j][1].disturbance) for j in idx],
            force_limit=[jobs[j][0].scenario.force_limit for j in idx],
            sensor=sensor,
            record=("e", "F", "l"),  # l: the leg rates of the actuator energy
            on_infeasible="mark",
            sensor_noise=noise,
            implementation=None if impl.is_ideal else impl,
        )
        del noise
        for b, j in enumerate(idx):
            out, point = outs[j], jobs[j][0]
            status = str(batch.status[b])
            if status == "infeasible":
                out.update(
                    status="infeasible",
                    reason=_first_line(batch.errors[b]),
                    smc_eps_margin=math.nan,
                )
            elif status == "diverged":
                out.update(
                    status="diverged",
                    reason=_first_line(batch.errors[b]),
                    divergence_time_s=float(batch.divergence_time[b]),
                )
                res = _run_result(batch, b)
                if len(res):
                    out["peak_force_N"] = float(np.max(np.abs(res.F)))
            else:
                out.update(_row_metrics(_run_result(batch, b), point))
    return outs


def run_one(point: PointSpec, d: Draw, controller: str, *, seed: int) -> dict:
    """One run of a draw (a batch of one); returns its status and metric columns."""
    return run_batch([(point, d, controller)], seed=seed)[0]


def run_chunk(spec: StudySpec, k: int) -> list[dict]:
    """The rows of chunk ``k`` (run ids ``spec.chunk_runs(k)``), in run-id order; its runs
    are simulated as one batch per time grid."""
    if not 0 <= k < spec.n_chunks:
        raise ValueError(f"chunk {k} outside 0..{spec.n_chunks - 1}")
    draws: dict[tuple[int, int], Draw] = {}
    heads, jobs = [], []
    for run_id in spec.chunk_runs(k):
        p, s, c = spec.run_address(run_id)
        point = spec.points[p]
        if (p, s) not in draws:
            draws[(p, s)] = draw(point, spec.seed, s)
        heads.append({"run_id": run_id, "point": p, "sample": s, "controller": spec.controllers[c]})
        jobs.append((point, draws[(p, s)], spec.controllers[c]))
    rows = []
    for row, (point, d, _), res in zip(heads, jobs, run_batch(jobs, seed=spec.seed), strict=True):
        row.update(
            status=res.pop("status"),
            reason=res.pop("reason"),
            divergence_time_s=res.pop("divergence_time_s"),
        )
        for key, value in point.grid_values.items():
            row[f"grid_{key}"] = value
        row.update(d.values)
        row.update(res)
        rows.append(row)
    return rows
