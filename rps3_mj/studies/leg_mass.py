"""Leg-mass study: how heavy may the legs be before a controller that ignores them fails?

The plant has legs of ``mass`` kg each (:meth:`rps3_mj.LegParams.with_mass` of the mesh
defaults: the same shapes in a denser or lighter material; ``mass = 0`` is the paper's
massless-leg model). Each controller (FL, SMC, the paper's gains of
:mod:`rps3_mj.studies.scenarios`) runs the ``nominal`` scenario (or any named one) with

* ``model = "massless"``: the controller's model has massless legs (the paper's model);
* ``model = "legs"``: the controller knows the legs (its Params carry the plant's LegParams).

Metrics per run (all on the TRUE state, as :func:`rps3_mj.sim.results.metrics`): RMS and peak
``|e|`` over the second half of the run, the reaching time into the scenario's band
(2 mrad, 2 mrad, 1 mm; inf if the run ends outside it) and the peak ``|F|``. A run *meets the
band* when every axis has a finite reaching time. Pure functions returning frozen dataclasses;
nothing prints, plots or writes files (``validate/leg_mass_study.py`` does that).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rps3_mj.errors import SimulationDiverged
from rps3_mj.model.legs import LegParams
from rps3_mj.model.params import Params
from rps3_mj.sim.loop import run_scenario
from rps3_mj.sim.plants import Plant
from rps3_mj.sim.results import metrics
from rps3_mj.sim.scenario import Scenario
from rps3_mj.studies import scenarios

__all__ = [
    "MASSES",
    "MODELS",
    "LegMassCase",
    "LegMassRow",
    "band_limit",
    "case_scenario",
    "plant_params",
    "run_case",
    "run_study",
]

#: Default leg masses (kg per leg): 0 to 3 kg in 0.25 kg steps.
MASSES: tuple[float, ...] = tuple(0.25 * k for k in range(13))
#: What the controller's model assumes about the legs.
MODELS: tuple[str, ...] = ("massless", "legs")


def plant_params(mass: float, base: Params = Params()) -> Params:
    """``base`` with legs of ``mass`` kg each (mesh-default shapes); ``mass == 0``: no legs."""
    if not (math.isfinite(mass) and mass >= 0.0):
        raise ValueError(f"leg mass must be finite and >= 0 kg, got {mass!r}")
    return base.replace(legs=None if mass == 0.0 else LegParams().with_mass(mass))


@dataclass(frozen=True)
class LegMassCase:
    """One run: leg mass (kg), controller (``"fl"``/``"smc"``), model (:data:`MODELS`),
    scenario name, plant (``"mujoco"``/``"analytic"``) and duration (s, None = scenario's)."""

    mass: float
    controller: str
    model: str
    scenario: str = "nominal"
    plant: str = "mujoco"
    duration: float | None = None

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        if self.controller not in ("fl", "smc"):
            raise ValueError(f"controller must be 'fl' or 'smc', got {self.controller!r}")
        Plant(self.plant)  # raises ValueError for an unknown plant
        plant_params(self.mass)


def case_scenario(case: LegMassCase) -> Scenario:
    """The scenario of ``case``: the named one with the legged plant and the case's model."""
    base = scenarios.get(case.scenario)
    plant = plant_params(case.mass, base.plant_params)
    believed = base.controller_params.replace(legs=plant.legs if case.model == "legs" else None)
    return dataclasses.replace(base, plant_params=plant, controller_params=believed)


@dataclass(frozen=True)
class LegMassRow:
    """Metrics of one :class:`LegMassCase`; axes (phi, theta, Zc) in rad, rad, m.

    Attributes:
        case: the run.
        status: ``"ok"`` or ``"diverged"`` (then the metrics cover the samples up to then).
        rms_steady, peak_steady: (3,) RMS and largest ``|e|`` over the second half of the run.
        reaching_time: (3,) s, inf when the run ends outside the band.
        peak_force: largest ``|F_i|`` (N).
        band: (3,) the reaching band.
    """

    case: LegMassCase
    status: str
    rms_steady: tuple[float, float, float]
    peak_steady: tuple[float, float, float]
    reaching_time: tuple[float, float, float]
    peak_force: float
    band: tuple[float, float, float]

    @property
    def meets_band(self) -> bool:
        """Every axis ends (and stays) inside the reaching band."""
        return self.status == "ok" and all(math.isfinite(t) for t in self.reaching_time)

    @property
    def band_ratio(self) -> float:
        """Largest steady peak ``|e|`` / band over the axes (< 1: inside the band)."""
        return float(max(p / b for p, b in zip(self.peak_steady, self.band, strict=True)))


def _check_plant_model(model, params: Params) -> None:
    """Refuse a MuJoCo model whose legs are not the plant's (a builder without leg support)."""
    if params.legs is None:
        return
    cyl = model.body("leg1_cylinder")
    if not np.isclose(float(cyl.mass[0]), params.legs.cylinder_mass, rtol=1e-9):
        raise RuntimeError(
            f"the MuJoCo model's leg1_cylinder has mass {float(cyl.mass[0]):.3g} kg, the plant's "
            f"LegParams {params.legs.cylinder_mass:.3g} kg: rps3_mj.mj.builder.build does not "
            f"build physical legs from Params.legs"
        )


def run_case(case: LegMassCase) -> LegMassRow:
    """Simulate one case and summarise it (a divergence becomes ``status="diverged"``)."""
    scen = case_scenario(case)
    mj_model = None
    if Plant(case.plant) is Plant.MUJOCO:
        from rps3_mj.mj import builder

        mj_model = builder.build(scen.plant_params, visual=False)
        _check_plant_model(mj_model, scen.plant_params)
    status = "ok"
    try:
        result = run_scenario(
            scen, case.controller, plant=case.plant, duration=case.duration, mj_model=mj_model
        )
    except SimulationDiverged as exc:
        result, status = exc.result, "diverged"
    m = metrics(result, scen.reach_band)

    def triple(a: NDArray) -> tuple[float, float, float]:
        return (float(a[0]), float(a[1]), float(a[2]))

    return LegMassRow(
        case=case,
        status=status,
        rms_steady=triple(m.rms_steady),
        peak_steady=triple(m.peak_steady),
        reaching_time=triple(m.reaching_time),
        peak_force=float(m.peak_force),
        band=triple(m.band),
    )


def run_study(
    masses: Iterable[float] = MASSES,
    controllers: Sequence[str] = ("fl", "smc"),
    *,
    scenario: str = "nominal",
    plant: str = "mujoco",
    duration: float | None = None,
    workers: int = 1,
    progress: Callable[[LegMassRow], None] | None = None,
) -> list[LegMassRow]:
    """Every (mass, controller, model) case; at mass 0 both models are the same, so only
    ``"massless"`` runs there (and is reported for both). Rows in (mass, controller, model)
    order. ``workers > 1`` runs cases in that many processes."""
    cases, aliases = [], []
    for mass in masses:
        for c in controllers:
            for model in MODELS:
                case = LegMassCase(float(mass), c, model, scenario, plant, duration)
                if mass == 0.0 and model == "legs":
                    aliases.append(case)
                else:
                    cases.append(case)
    rows: list[LegMassRow] = []
    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(ProcessPoolExecutor(workers)) if workers > 1 else None
        for row in (pool.map if pool else map)(run_case, cases):
            rows.append(row)
            if progress is not None:
                progress(row)
    by_case = {r.case: r for r in rows}
    for a in aliases:
        src = by_case[dataclasses.replace(a, model="massless")]
        by_case[a] = dataclasses.replace(src, case=a)
    order = {m: k for k, m in enumerate(MODELS)}
    return sorted(
        by_case.values(), key=lambda r: (r.case.mass, r.case.controller, order[r.case.model])
    )


def band_limit(
    rows: Sequence[LegMassRow], controller: str, model: str = "massless"
) -> tuple[float | None, float | None]:
    """Where ``(controller, model)`` stops meeting the band.

    Returns:
        ``(first_failing_mass, crossing_mass)``: the smallest studied mass whose run does not
        meet the band (a reaching time is inf; None if all meet it), and the mass where the
        largest steady peak/band ratio (:attr:`LegMassRow.band_ratio`) first reaches 1,
        interpolated linearly between the neighbouring studied masses (None if it stays below
        1, or is already >= 1 at the lightest one).
    """
    sel = sorted(
        (r for r in rows if r.case.controller == controller and r.case.model == model),
        key=lambda r: r.case.mass,
    )
    first = next((r.case.mass for r in sel if not r.meets_band), None)
    k = next((k for k, r in enumerate(sel) if r.band_ratio >= 1.0), None)
    if k is None or k == 0:
        return first, None
    lo, hi = sel[k - 1], sel[k]
    r0, r1 = lo.band_ratio, hi.band_ratio
    crossing = lo.case.mass + (1.0 - r0) / (r1 - r0) * (hi.case.mass - lo.case.mass)
    return first, float(crossing)
