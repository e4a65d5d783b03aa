"""Running one chunk of a study: draws -> closed-loop runs -> one summary row per run.

A chunk is the unit of work (one task on a worker) and of the store: run ids
``[k chunk, (k + 1) chunk)``, simulated together as one batch
(:func:`rps3_mj.sim.batch.simulate_batch`) per time grid. :func:`run_chunk` is a pure function of the spec and the chunk
index, so a chunk redone after a crash gives the same rows.

Row columns (units in the names; angles in rad, Zc in m): ``run_id``, ``point``, ``sample``,
``controller``, ``status`` (``ok``/``diverged``/``infeasible``), ``reason``,
``divergence_time_s``, ``grid_<key>`` per grid key, every drawn value (see
:mod:`rps3_mj.studies.robustness.sampling`), then the metrics: ``rms_steady_<axis>``,
``peak_steady_<axis>``, ``mean_steady_<axis>`` (signed mean: the steady-state offset) over the
final ``steady_fraction`` of the run, ``reaching_time_<axis>_s``
(|e| stays inside the band from then on; inf if it never does), ``reach_s`` (slowest axis),
``peak_force_N``, ``rms_force_N`` (over legs and samples), ``chattering_N_per_s`` (total
variation of F per second over the steady window, mean over legs), ``success`` (ok, reached
the band and stayed inside it over the steady window on every axis), ``smc_eps_margin``
(``min eps / f_m`` over the axes for the SMC under a disturbance, inf without one; empty for FL).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from rps3_mj.control.controllers import (FeedbackLinearization, SlidingModeController,
                                         matched_perturbation_bound)
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.results import Result, metrics
from rps3_mj.studies.robustness.sampling import Draw, draw, noise_rng
from rps3_mj.studies.robustness.sensing import NoisySensing
from rps3_mj.studies.robustness.spec import AXES, PointSpec, StudySpec

__all__ = ["run_chunk", "run_batch", "run_one", "METRIC_COLUMNS"]

_UNITS = ("rad", "rad", "m")

#: Metric columns of a row, in order.
METRIC_COLUMNS = tuple(
    [f"rms_steady_{a}_{u}" for a, u in zip(AXES, _UNITS)]
    + [f"peak_steady_{a}_{u}" for a, u in zip(AXES, _UNITS)]
    + [f"mean_steady_{a}_{u}" for a, u in zip(AXES, _UNITS)]
    + [f"reaching_time_{a}_s" for a in AXES]
    + ["reach_s", "peak_force_N", "rms_force_N", "chattering_N_per_s", "success",
       "smc_eps_margin"])


def _empty_metrics() -> dict:
    return {c: (False if c == "success" else math.nan) for c in METRIC_COLUMNS}


def _row_metrics(res: Result, point: PointSpec) -> dict:
    m = metrics(res, point.band, steady_fraction=point.steady_fraction)
    t, F = res.t, res.F
    steady = t >= t[0] + (1.0 - point.steady_fraction) * (t[-1] - t[0])
    Fs, ts = F[steady], t[steady]
    chat = float(np.mean(np.sum(np.abs(np.diff(Fs, axis=0)), axis=0)) / (ts[-1] - ts[0])) \
        if len(ts) >= 2 else math.nan
    out = {}
    for a, u, v in zip(AXES, _UNITS, m.rms_steady):
        out[f"rms_steady_{a}_{u}"] = float(v)
    for a, u, v in zip(AXES, _UNITS, m.peak_steady):
        out[f"peak_steady_{a}_{u}"] = float(v)
    for a, u, v in zip(AXES, _UNITS, np.mean(res.e[steady], axis=0)):
        out[f"mean_steady_{a}_{u}"] = float(v)
    for a, v in zip(AXES, m.reaching_time):
        out[f"reaching_time_{a}_s"] = float(v)
    out["reach_s"] = float(max(m.reaching_time))
    out["peak_force_N"] = float(m.peak_force)
    out["rms_force_N"] = float(np.sqrt(np.mean(F**2)))
    out["chattering_N_per_s"] = chat
    out["success"] = bool(math.isfinite(out["reach_s"])
                          and all(p <= b for p, b in zip(m.peak_steady, point.band)))
    return out


def _eps_margin(point: PointSpec, d: Draw) -> float:
    dist = d.disturbance
    if dist is None or dist.kind == "none" or dist.amplitude == 0.0:
        return math.inf
    sc = point.scenario
    t = np.linspace(0.0, point.duration, 201)
    r = sc.reference(t)
    fm = matched_perturbation_bound(d.controller_params, r.x, r.xd, dist.peak)
    eps = np.asarray(point.smc_gains.eps)
    with np.errstate(divide="ignore"):
        return float(np.min(np.where(fm > 0.0, eps / np.maximum(fm, 1e-300), np.inf)))


def _wrapped(point: PointSpec) -> bool:
    """Does the run need :class:`NoisySensing` (noise on its sensor)? Noise-free encoders are
    the batch's own (``sensor="encoders"``: leg lengths of the plant, the controller's FK)."""
    n = point.noise
    keys = ("pose_std", "pose_rate_std") if point.sensor == "pose" else \
        ("encoder_std", "encoder_rate_std")
    return any(max(n[k]) > 0.0 for k in keys)


def _controller(point: PointSpec, d: Draw, controller: str, *, seed: int,
                x0: np.ndarray) -> Any:
    """The run's controller, behind the noisy sensing when the spec asks for noise."""
    sc = point.scenario
    if controller == "fl":
        ctrl: Any = FeedbackLinearization(d.controller_params, point.fl_gains)
    else:
        ctrl = SlidingModeController(d.controller_params, point.smc_gains)
    n = point.noise
    std = n["pose_std"] if point.sensor == "pose" else n["encoder_std"]
    rate_std = n["pose_rate_std"] if point.sensor == "pose" else n["encoder_rate_std"]
    if _wrapped(point):
        samples = int(round(point.duration / sc.control_dt)) + 1
        ctrl = NoisySensing(ctrl, point.sensor, d.plant_params, std=std, rate_std=rate_std,
                            rng=noise_rng(seed, d.sample), samples=samples,
                            control_dt=sc.control_dt, x0=x0)
    return ctrl


def _first_line(msg: str | None) -> str:
    return (msg or "").splitlines()[0] if msg else ""


def run_batch(jobs: Sequence[tuple[PointSpec, Draw, str]], *, seed: int) -> list[dict]:
    """Simulate runs ``(point, draw, controller)`` as batches (one per time grid and plant)
    with :func:`rps3_mj.sim.batch.simulate_batch`; returns each run's status and metric
    columns, in the order of ``jobs``."""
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
            sensor = "pose" if _wrapped(point) else point.sensor
            groups.setdefault((point.plant_name, point.duration, sc.dt, sc.control_dt,
                               sensor), []).append(j)
    for (plant, duration, dt, control_dt, sensor), idx in groups.items():
        x0s, ctrls = [], []
        for j in idx:
            point, d, controller = jobs[j]
            x0 = point.scenario.reference(0.0).x + np.asarray(d.initial_offset)
            x0s.append(x0)
            ctrls.append(_controller(point, d, controller, seed=seed, x0=x0))
        batch = simulate_batch(
            ctrls, [jobs[j][0].scenario.reference for j in idx], x0=np.array(x0s),
            xd0=np.zeros((len(idx), 3)), duration=duration,
            plant_params=[jobs[j][1].plant_params for j in idx], plant=plant, dt=dt,
            control_dt=control_dt, disturbance=[jobs[j][1].disturbance for j in idx],
            force_limit=[jobs[j][0].scenario.force_limit for j in idx], sensor=sensor,
            record=("e", "F"), on_infeasible="mark")
        for b, j in enumerate(idx):
            out, point = outs[j], jobs[j][0]
            status = str(batch.status[b])
            if status == "infeasible":
                out.update(status="infeasible", reason=_first_line(batch.errors[b]),
                           smc_eps_margin=math.nan)
            elif status == "diverged":
                out.update(status="diverged", reason=_first_line(batch.errors[b]),
                           divergence_time_s=float(batch.divergence_time[b]))
                res = batch[b]
                if len(res):
                    out["peak_force_N"] = float(np.max(np.abs(res.F)))
            else:
                out.update(_row_metrics(batch[b], point))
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
        heads.append({"run_id": run_id, "point": p, "sample": s,
                      "controller": spec.controllers[c]})
        jobs.append((point, draws[(p, s)], spec.controllers[c]))
    rows = []
    for row, (point, d, _), res in zip(heads, jobs, run_batch(jobs, seed=spec.seed)):
        row.update(status=res.pop("status"), reason=res.pop("reason"),
                   divergence_time_s=res.pop("divergence_time_s"))
        for key, value in point.grid_values.items():
            row[f"grid_{key}"] = value
        row.update(d.values)
        row.update(res)
        rows.append(row)
    return rows
