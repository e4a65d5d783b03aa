"""Random draws of a study: one :class:`Draw` per (grid point, sample), seeded by the sample.

Seeds: the draws of sample ``i`` come from ``numpy.random.default_rng([seed, i, 0])`` and its
measurement noise from ``default_rng([seed, i, 1])``, so a run's numbers depend only on the
spec and its run id (never on chunking, worker count or order), and every controller and every
grid point sees the same underlying random numbers for sample ``i`` (paired comparisons,
common random numbers across levels). Every slot consumes exactly one uniform variate
``u ~ U(0, 1)`` whether it is fixed or drawn, mapped to the slot's distribution
(uniform: ``a + (b - a) u``, normal: ``a + b Phi^-1(u)``), so a slot's value never depends on
the kind of another slot.

Slot order: plant R, r, m_p, Ixx, Iyy, Izz, I; mismatch R, ..., Izz, I; disturbance
amplitude, frequency, onset; initial offset phi, theta, Zc. The common inertia factor I
multiplies Ixx, Iyy and Izz: ``plant Ixx = base Ixx (1 + u_Ixx) (1 + u_I)``, controller
``Ixx = plant Ixx k (1 + scale delta_Ixx) (1 + scale delta_I)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri

from rps3_mj.model.kinematics import X_NAMES, X_UNITS
from rps3_mj.model.params import Params
from rps3_mj.sim.scenario import Disturbance, DisturbanceKind
from rps3_mj.studies.robustness.spec import (
    INERTIA_KEY,
    PARAM_NAMES,
    PARAM_UNITS,
    Dist,
    PointSpec,
)

__all__ = ["N_SLOTS", "Draw", "draw", "noise_rng"]

#: Uniform variates consumed per sample.
N_SLOTS = 2 * (len(PARAM_NAMES) + 1) + 3 + 3


@dataclass(frozen=True)
class Draw:
    """The drawn values of one sample at one grid point.

    Attributes:
        point, sample: where it belongs.
        values: ``{column: value}`` of every value that defines the run (units in the names).
        plant_params, controller_params: the manipulator and the controller's model, or None
            when the draw is infeasible.
        disturbance: the leg-force disturbance (None when infeasible).
        initial_offset: (3,) x(0) - x_r(0) (rad, rad, m).
        reason: why the draw is infeasible ('' when feasible).
    """

    point: int
    sample: int
    values: dict
    plant_params: Params | None
    controller_params: Params | None
    disturbance: Disturbance | None
    initial_offset: tuple[float, float, float]
    reason: str = ""

    @property
    def feasible(self) -> bool:
        return not self.reason


def _raw(d: Dist, u: float) -> float:
    """The distribution's variate for the uniform variate u (before bias and base)."""
    if d.kind == "fixed":
        return 0.0 if d.relative else d.a
    if d.kind == "uniform":
        return d.a + (d.b - d.a) * u
    return d.a + d.b * float(ndtri(u)) if d.b > 0.0 else d.a


def _value(d: Dist, u: float, base: float) -> float:
    """The slot value for the uniform variate u: the variate itself, or for a relative Dist
    ``base (1 + bias + variate)``."""
    x = _raw(d, u)
    return base * (1.0 + d.bias + x) if d.relative else x


def noise_rng(seed: int, sample: int) -> np.random.Generator:
    """The generator of sample ``sample``'s measurement noise."""
    return np.random.default_rng([seed, sample, 1])


def draw(point: PointSpec, seed: int, sample: int) -> Draw:
    """Draw sample ``sample`` of the study at ``point`` (see the module docstring)."""
    rng = np.random.default_rng([seed, sample, 0])
    u = [float(v) for v in np.clip(rng.random(N_SLOTS), 1e-300, 1.0 - 1e-16)]  # Phi^-1 finite
    sc = point.scenario
    base, base_ctrl = sc.plant_params, sc.controller_params
    values: dict = {}
    plant_kw, ctrl_kw = {}, {}
    k = 0
    inertias = ("Ixx", "Iyy", "Izz")
    for name in PARAM_NAMES:
        plant_kw[name] = _value(point.plant[name], u[k], getattr(base, name))
        k += 1
    plant_i = _value(point.plant[INERTIA_KEY], u[k], 1.0)
    k += 1
    for name in inertias:
        plant_kw[name] *= plant_i
    scale = point.mismatch_scale
    for name in PARAM_NAMES:
        ratio = getattr(base_ctrl, name) / getattr(base, name)
        d = point.mismatch[name]
        delta = d.bias + _raw(d, u[k])  # mismatch Dists are relative
        ctrl_kw[name] = plant_kw[name] * ratio * (1.0 + scale * delta)
        k += 1
    d = point.mismatch[INERTIA_KEY]
    ctrl_i = 1.0 + scale * (d.bias + _raw(d, u[k]))
    k += 1
    for name in inertias:
        ctrl_kw[name] *= ctrl_i
    amp = _value(point.amplitude, u[k], 0.0)
    freq = _value(point.frequency, u[k + 1], 0.0)
    onset = _value(point.onset, u[k + 2], 0.0)
    k += 3
    offset = tuple(_value(point.initial_offset[j], u[k + j], 0.0) for j in range(3))
    values.update({f"plant_{n}_{PARAM_UNITS[n]}": plant_kw[n] for n in PARAM_NAMES})
    values.update({f"ctrl_{n}_{PARAM_UNITS[n]}": ctrl_kw[n] for n in PARAM_NAMES})
    for name in PARAM_NAMES:
        values[f"mismatch_{name}_rel"] = (
            ctrl_kw[name] / plant_kw[name] - 1.0 if plant_kw[name] != 0.0 else math.nan
        )
    values.update(
        {
            "dist_kind": point.disturbance_kind,
            "dist_amplitude_N": amp,
            "dist_frequency_Hz": freq,
            "dist_onset_s": onset,
        }
    )
    for ax, unit, v in zip(X_NAMES, X_UNITS, offset, strict=True):
        values[f"x0_offset_{ax}_{unit}"] = v
    reason = ""
    plant = ctrl = dist = None
    try:
        plant = base.replace(**plant_kw)
    except ValueError as exc:
        reason = f"plant: {exc}"
    if not reason:
        try:
            ctrl = base_ctrl.replace(**ctrl_kw)
        except ValueError as exc:
            reason = f"controller model: {exc}"
    if not reason:
        try:
            dist = Disturbance(
                DisturbanceKind(point.disturbance_kind), amp, freq, onset, point.channel
            )
        except ValueError as exc:
            reason = f"disturbance: {exc}"
    return Draw(
        point=point.index,
        sample=sample,
        values=values,
        plant_params=plant,
        controller_params=ctrl,
        disturbance=dist,
        initial_offset=(offset[0], offset[1], offset[2]),
        reason=reason,
    )
