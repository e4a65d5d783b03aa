"""Worst case over a study's uncertainty box, next to its Monte-Carlo draws (issue 21).

Random draws almost never land on the box's corners, where the worst case of a monotone
effect sits. :func:`search` evaluates every corner of the box (2^d runs for d drawn mismatch
factors), then runs ``scipy.optimize.differential_evolution`` over the box (bounded; the
corners and the centre are its initial population, every generation one batch of runs) and
reports the worst draw found and whether any Monte-Carlo draw of the same level was as bad.

The box: the grid point's uniform mismatch factors (:class:`~rps3_mj.studies.robustness.spec.Dist`
``uniform``, ``(a, b)`` = (-spread, spread) plus ``bias``), in normalised coordinates
``z`` in [-1, 1]^d (``z = -1``: the low end, ``+1``: the high end), scaled by the point's
``mismatch_scale`` as the draws are (:func:`~rps3_mj.studies.robustness.sampling.draw`); the
plant, disturbance and initial offset are those of sample 0 (the uncertainty study's are fixed).

Badness of a run (:func:`badness`): ``max_k peak_steady_k / band_k`` over the axes (> 1:
outside the band), infinite for a run that diverged or was infeasible.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rps3_mj.studies.robustness.runs import run_batch
from rps3_mj.studies.robustness.sampling import Draw, draw
from rps3_mj.studies.robustness.spec import (
    INERTIA_KEY,
    PARAM_NAMES,
    PARAM_UNITS,
    PointSpec,
    steady_column,
)

__all__ = ["WorstCase", "badness", "box_draw", "box_keys", "search"]

_INERTIAS = ("Ixx", "Iyy", "Izz")


def box_keys(point: PointSpec) -> tuple[str, ...]:
    """The drawn (uniform, non-degenerate) mismatch factors of ``point``, in slot order."""
    keys = []
    for name in (*PARAM_NAMES, INERTIA_KEY):
        d = point.mismatch[name]
        if d.kind == "normal" and d.b > 0.0:
            raise ValueError(f"mismatch {name!r} is normal: the uncertainty box is unbounded")
        if d.kind == "uniform" and d.b > d.a:
            keys.append(name)
    return tuple(keys)


def box_draw(point: PointSpec, z: Sequence[float], *, seed: int) -> Draw:
    """The draw at normalised box coordinates ``z`` (one per :func:`box_keys`, in [-1, 1]).

    Raises:
        ValueError: ``z`` of the wrong length or outside [-1, 1].
    """
    keys = box_keys(point)
    zz = np.asarray(z, dtype=float)
    if zz.shape != (len(keys),) or np.any(np.abs(zz) > 1.0 + 1e-12):
        raise ValueError(f"z must be {len(keys)} values in [-1, 1], got {zz.tolist()}")
    base = draw(point, seed, 0)
    if not base.feasible:
        raise ValueError(f"sample 0 of point {point.index} is infeasible: {base.reason}")
    sc = point.scenario
    plant = base.plant_params
    delta = {}
    for name in (*PARAM_NAMES, INERTIA_KEY):
        d = point.mismatch[name]
        u = (zz[keys.index(name)] + 1.0) / 2.0 if name in keys else 0.0
        raw = d.a + (d.b - d.a) * u if d.kind == "uniform" else (0.0 if d.relative else d.a)
        delta[name] = d.bias + raw
    scale = point.mismatch_scale
    kw = {}
    for name in PARAM_NAMES:
        ratio = getattr(sc.controller_params, name) / getattr(sc.plant_params, name)
        kw[name] = getattr(plant, name) * ratio * (1.0 + scale * delta[name])
    for name in _INERTIAS:
        kw[name] *= 1.0 + scale * delta[INERTIA_KEY]
    try:
        ctrl = sc.controller_params.replace(**kw)
    except ValueError as exc:
        return dataclasses.replace(base, controller_params=None, reason=f"controller: {exc}")
    values = dict(base.values)
    for name in PARAM_NAMES:
        values[f"ctrl_{name}_{PARAM_UNITS[name]}"] = kw[name]
        values[f"mismatch_{name}_rel"] = kw[name] / getattr(plant, name) - 1.0
    return dataclasses.replace(base, sample=-1, values=values, controller_params=ctrl)


def badness(row: dict, band: Sequence[float]) -> float:
    """``max_k peak_steady_k / band_k`` of a run's row (inf unless its status is ok)."""
    if row.get("status") != "ok":
        return math.inf
    return max(
        float(row[steady_column("peak", k)]) / float(b) for k, b in zip(range(3), band, strict=True)
    )


@dataclass(frozen=True)
class WorstCase:
    """The worst draw found for one controller at one grid point.

    Attributes:
        point, controller: where.
        keys: the box's factors; z: the worst draw's normalised coordinates (-1..1 each);
            mismatch: its relative controller-model errors ``{factor: ctrl / plant - 1}``.
        badness: its :func:`badness`; row: its metric columns.
        corner_badness: the worst over the 2^d corners alone.
        runs: runs evaluated (corners + optimiser).
        mc_badness: the worst over the Monte-Carlo rows given (NaN if none); mc_n: how many.
        mc_as_bad: some Monte-Carlo draw was at least as bad as the worst found.
    """

    point: int
    controller: str
    keys: tuple[str, ...]
    z: tuple[float, ...]
    mismatch: dict
    badness: float
    row: dict
    corner_badness: float
    runs: int
    mc_badness: float
    mc_n: int
    mc_as_bad: bool

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def search(
    point: PointSpec,
    controller: str,
    *,
    seed: int,
    mc_rows: Sequence[dict] = (),
    maxiter: int = 6,
    optimiser_seed: int = 0,
) -> WorstCase:
    """Corners, then differential evolution over the box, for ``controller`` at ``point``.

    Args:
        point: the grid point (its mismatch box, scale, band and scenario).
        controller: ``"smc"`` or ``"fl"``.
        seed: the study's seed (sample 0's plant, disturbance and initial offset).
        mc_rows: the study's rows of this point and controller (for the comparison).
        maxiter: generations of differential evolution (population: the 2^d corners and
            the centre; ``updating="deferred"``, so each generation is one batch of runs).
        optimiser_seed: seed of the optimiser's mutation and crossover.
    """
    from scipy.optimize import differential_evolution

    keys = box_keys(point)
    d = len(keys)
    if d == 0:
        raise ValueError(f"point {point.index} has no drawn mismatch factor: no box to search")
    seen: list[tuple[float, NDArray[np.float64], dict]] = []

    def evaluate(Z: NDArray[np.float64]) -> list[float]:
        jobs = [(point, box_draw(point, np.clip(z, -1.0, 1.0), seed=seed), controller) for z in Z]
        rows = run_batch(jobs, seed=seed)
        out = []
        for z, row in zip(Z, rows, strict=True):
            b = badness(row, point.band)
            seen.append((b, np.clip(z, -1.0, 1.0), row))
            out.append(b)
        return out

    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=d)))
    corner_bad = max(evaluate(corners))
    init = np.vstack([corners, np.zeros((1, d))])

    def objective(X: NDArray[np.float64]) -> NDArray[np.float64]:
        # X: (d, S) with vectorized=True; maximise badness (finite stand-in for divergence)
        b = np.array(evaluate(X.T))
        return -np.where(np.isfinite(b), b, 1e6)

    differential_evolution(
        objective,
        bounds=[(-1.0, 1.0)] * d,
        init=init,
        maxiter=maxiter,
        vectorized=True,
        updating="deferred",
        polish=False,
        tol=0.0,
        rng=np.random.default_rng(optimiser_seed),
    )
    worst_b, worst_z, worst_row = max(seen, key=lambda s: s[0])
    wd = box_draw(point, [float(v) for v in worst_z], seed=seed)
    mism = {k: float(wd.values[f"mismatch_{k}_rel"]) for k in PARAM_NAMES if k in keys}
    if INERTIA_KEY in keys:
        mism[INERTIA_KEY] = float(wd.values["mismatch_Ixx_rel"])
    mc = [badness(r, point.band) for r in mc_rows if r.get("status") != "infeasible"]
    mc_b = max(mc) if mc else math.nan
    return WorstCase(
        point=point.index,
        controller=controller,
        keys=keys,
        z=tuple(float(v) for v in worst_z),
        mismatch=mism,
        badness=float(worst_b),
        row={k: v for k, v in worst_row.items() if not isinstance(v, np.ndarray)},
        corner_badness=float(corner_bad),
        runs=len(seen),
        mc_badness=float(mc_b),
        mc_n=len(mc),
        mc_as_bad=bool(mc and mc_b >= worst_b * (1.0 - 1e-9)),
    )
