"""Reproduction of the paper's section 4: the run matrix, its metrics and the claim checks.

The paper's simulation study (figs. 4-18) compares SMC and FL on five experiments; this module
turns it into a matrix of :class:`Case` runs (scenario x controller x plant x sensing x SMC
switching function), computes one :class:`CaseMetrics` per run and judges the paper's claims
(a)-(g) as :class:`ClaimCheck` values (holds / does not hold, with the numbers behind it).
Everything is a pure function returning frozen dataclasses; nothing prints, plots or writes
files (:mod:`rps3_mj.outputs.paper_figures` and ``validate/paper_figures.py`` do that).

Scenarios (:data:`SCENARIO_LABELS`): the named ones of :mod:`rps3_mj.studies.scenarios` (``nominal``,
``step``, ``sine``, ``uncertain``: every value they fix is documented there) plus two built
here from ``uncertain`` by changing only the controller's model parameters:

* ``geometric``: controller believes Table 1's uncertain R, r; nominal m_p and inertia;
* ``inertial``: controller believes Table 1's uncertain m_p, Ixx, Iyy, Izz; nominal R, r.

The plant is always nominal. ``Case.switching`` replaces the SMC's switching function
(scenario default: saturation) for the chattering claim (g).

Metrics: :func:`rps3_mj.sim.results.metrics` (the one definition, on the TRUE state recorded in
:class:`rps3_mj.sim.results.Result`) with the default windows: steady window = the second half
of the requested duration (t >= 5 s of 10 s), steady-state error = signed mean over its last
fifth (the last 2 s); :class:`CaseMetrics` labels them with their :class:`Case`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import multiprocessing
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control.controllers import Switching
from rps3_mj.errors import ForwardKinematicsError
from rps3_mj.model import kinematics as kin
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.model.params import Params
from rps3_mj.sim.loop import run_scenarios
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.results import (
    FINAL_FRACTION,
    STEADY_FRACTION,
    Metrics,
    Result,
    metrics,
)
from rps3_mj.sim.scenario import CONTROLLER_NAMES, Scenario
from rps3_mj.studies import scenarios

__all__ = [
    "DETAILS",
    "FAILURES",
    "QUICK_DURATION",
    "REACHING_PHASE_S",
    "SCENARIO_LABELS",
    "SOURCES",
    "STATEMENTS",
    "Case",
    "CaseMetrics",
    "ClaimCheck",
    "Reproduction",
    "believed_error",
    "case_metrics",
    "check_claims",
    "reproduce",
    "run_case",
    "run_cases",
    "scenario",
    "standard_cases",
]

#: Simulated time per run of the quick reproduction (s): past the disturbance onset (2 s), short
#: enough for a test. Its verdicts equal the 10 s run's (tests/test_paper_figures.py pins them).
QUICK_DURATION = 2.5

#: The reaching phase left out of :attr:`CaseMetrics.late_peak_force` (s): claim (c)'s peak sits
#: at t = 0, set by the initial offset and the gains; (c.run) compares the peak after it.
REACHING_PHASE_S = 0.1
#: Scenario labels of the matrix (``geometric`` and ``inertial`` are built here).
SCENARIO_LABELS = ("nominal", "step", "sine", "uncertain", "geometric", "inertial")
_UNCERTAIN_LABELS = ("geometric", "inertial", "uncertain")


# --------------------------------------------------------------------------------------------
# the matrix
# --------------------------------------------------------------------------------------------
def scenario(label: str) -> Scenario:
    """The scenario called ``label`` (one of :data:`SCENARIO_LABELS`).

    ``geometric`` and ``inertial`` are :func:`rps3_mj.studies.scenarios.get` ``("uncertain")`` with the
    controller's parameters replaced by Table 1's uncertain geometry (R, r) or inertia
    (m_p, Ixx, Iyy, Izz) only, the rest nominal.

    Raises:
        ValueError: unknown label.
    """
    if label in ("nominal", "step", "sine", "uncertain"):
        return scenarios.get(label)
    if label not in ("geometric", "inertial"):
        raise ValueError(
            f"unknown scenario label {label!r}; expected one of {', '.join(SCENARIO_LABELS)}"
        )
    base = scenarios.get("uncertain")
    nominal, wrong = base.plant_params, Params.paper_uncertain()
    if label == "geometric":
        believed = nominal.replace(R=wrong.R, r=wrong.r)
        what = "controller believes Table 1's uncertain R, r (nominal inertia), plant nominal"
    else:
        believed = nominal.replace(m_p=wrong.m_p, Ixx=wrong.Ixx, Iyy=wrong.Iyy, Izz=wrong.Izz)
        what = "controller believes Table 1's uncertain m_p, I (nominal geometry), plant nominal"
    desc = base.description.split("; ")[0] + "; " + what
    return dataclasses.replace(
        base, name=label, description=desc, controller_params=believed, tags=(label,)
    )


@dataclass(frozen=True)
class Case:
    """One run of the matrix.

    Attributes:
        scenario: one of :data:`SCENARIO_LABELS`.
        controller: ``"smc"`` or ``"fl"``.
        plant: the simulated manipulator.
        sensor: what the controller reads (MuJoCo only; the analytic plant always gives the
            true state, recorded as ``POSE``).
        switching: SMC switching function, or None for the scenario's (saturation); must be
            None for FL.
    """

    scenario: str
    controller: str
    plant: Plant = Plant.MUJOCO
    sensor: Sensor = Sensor.POSE
    switching: Switching | None = None

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIO_LABELS:
            raise ValueError(
                f"Case.scenario must be one of {SCENARIO_LABELS}, got {self.scenario!r}"
            )
        if self.controller not in CONTROLLER_NAMES:
            raise ValueError(
                f"Case.controller must be one of {CONTROLLER_NAMES}, got {self.controller!r}"
            )
        object.__setattr__(self, "plant", Plant(self.plant))
        object.__setattr__(self, "sensor", Sensor(self.sensor))
        if self.plant is Plant.ANALYTIC and self.sensor is not Sensor.POSE:
            raise ValueError(
                "Case.sensor: the analytic plant gives the true state; only "
                "Sensor.POSE is meaningful there"
            )
        if self.switching is not None:
            object.__setattr__(self, "switching", Switching(self.switching))
            if self.controller != "smc":
                raise ValueError(
                    f"Case.switching applies to the SMC only, got controller {self.controller!r}"
                )

    @property
    def controller_label(self) -> str:
        """``"SMC"``, ``"FL"`` or e.g. ``"SMC (sign)"`` for a switching variant."""
        name = self.controller.upper()
        return f"{name} ({self.switching.value})" if self.switching is not None else name

    @property
    def key(self) -> str:
        """Unique name, e.g. ``"mujoco/encoders/geometric/smc"`` or ``".../smc-sign"``."""
        ctrl = self.controller + (f"-{self.switching.value}" if self.switching else "")
        return f"{self.plant.value}/{self.sensor.value}/{self.scenario}/{ctrl}"

    def build(self) -> Scenario:
        """The scenario with this case's switching function."""
        sc = scenario(self.scenario)
        if self.switching is not None:
            sc = dataclasses.replace(
                sc, smc_gains=dataclasses.replace(sc.smc_gains, switching=self.switching)
            )
        return sc


def standard_cases(plants: Iterable[Plant | str] = (Plant.MUJOCO,)) -> tuple[Case, ...]:
    """The matrix that the figures and claims need, per plant.

    Per plant: SMC and FL on every scenario label with the pose sensor (true state); SMC with
    ``sign`` and ``sigmoid`` on ``nominal`` and ``step`` (claim g). On MuJoCo also SMC and FL
    with the leg encoders on ``nominal`` (baseline: exact FK) and on the three uncertainty
    labels (claim f).
    """
    cases: list[Case] = []
    for p in plants:
        plant = Plant(p)
        for label in SCENARIO_LABELS:
            cases += [Case(label, c, plant) for c in ("smc", "fl")]
        for label in ("nominal", "step"):
            cases += [
                Case(label, "smc", plant, switching=sw)
                for sw in (Switching.SIGN, Switching.SIGMOID)
            ]
        if plant is Plant.MUJOCO:
            for label in ("nominal", *_UNCERTAIN_LABELS):
                cases += [Case(label, c, plant, Sensor.ENCODERS) for c in ("smc", "fl")]
    return tuple(cases)


def run_case(case: Case, *, duration: float | None = None) -> Result:
    """Simulate one case; a diverged run returns its partial result (``status`` in its
    metadata is ``"diverged"``, ``metadata["error"]`` the message).

    Args:
        case: the run.
        duration: simulated time (s), default the scenario's (10 s).
    """
    return _run_batch((case,), duration)[0][1]


def _run_batch(cases: Sequence[Case], duration: float | None) -> list[tuple[Case, Result]]:
    """Cases of one plant and sensor as one batched simulation (``run_scenarios``)."""
    scs = [c.build() for c in cases]
    batch = run_scenarios(
        scs,
        [c.controller for c in cases],
        plant=cases[0].plant,
        duration=duration,
        sensor=cases[0].sensor,
        threads=1,
    )
    out = []
    for case, sc, res in zip(cases, scs, batch, strict=True):
        meta = dict(
            res.metadata,
            case=case.key,
            scenario_label=case.scenario,
            requested_duration_s=sc.duration if duration is None else float(duration),
        )
        out.append((case, dataclasses.replace(res, metadata=meta)))
    return out


def run_cases(
    cases: Sequence[Case],
    *,
    duration: float | None = None,
    workers: int = 1,
    progress: Callable[[int, int, Case], None] | None = None,
) -> dict[Case, Result]:
    """Run every case: the cases of one plant and sensor as batched simulations
    (:mod:`rps3_mj.sim.batch`), split into chunks over ``workers`` processes (1: in this
    process, one batch per plant and sensor).

    Args:
        cases: the runs (duplicates are run once).
        duration: simulated time (s) of every run, default each scenario's.
        workers: number of worker processes (``spawn`` context: no state is shared).
        progress: optional ``progress(done, total, case)`` called as each run finishes.

    Returns:
        ``{case: result}`` in the order of ``cases``.
    """
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    unique = list(dict.fromkeys(cases))
    groups: dict[tuple, list[Case]] = {}
    for c in unique:
        groups.setdefault((c.plant, c.sensor), []).append(c)
    if workers == 1 or len(unique) <= 1:
        jobs = list(groups.values())
    else:  # about 2 chunks per worker, balanced by count; MuJoCo encoder runs first
        n_chunks = max(workers, min(len(unique), 2 * workers))
        per = max(1, -(-len(unique) // n_chunks))
        order = sorted(
            groups.values(),
            key=lambda g: (g[0].plant is not Plant.MUJOCO, g[0].sensor is not Sensor.ENCODERS),
        )
        jobs = [g[k : k + per] for g in order for k in range(0, len(g), per)]
    done: dict[Case, Result] = {}
    with contextlib.ExitStack() as stack:
        if workers == 1 or len(jobs) <= 1:
            batches = (_run_batch(job, duration) for job in jobs)
        else:
            ctx = multiprocessing.get_context("spawn")
            pool = stack.enter_context(ProcessPoolExecutor(max_workers=workers, mp_context=ctx))
            futures = [pool.submit(_run_batch, job, duration) for job in jobs]
            batches = (fut.result() for fut in as_completed(futures))
        for batch in batches:
            for case, res in batch:
                done[case] = res
                if progress is not None:
                    progress(len(done), len(unique), case)
    return {c: done[c] for c in unique}


# --------------------------------------------------------------------------------------------
# metrics
# --------------------------------------------------------------------------------------------
Triple = tuple[float, float, float]


def _per_axis(a: NDArray) -> Triple:
    return tuple(float(v) for v in np.asarray(a, dtype=float).reshape(3))  # type: ignore


def _through(name: str, *, per_axis: bool = False) -> property:
    """A read-only property returning ``self.metrics.<name>`` (per-axis arrays as tuples)."""

    def get(self: CaseMetrics):
        value = getattr(self.metrics, name)
        return _per_axis(value) if per_axis else value

    return property(
        get, doc=f"``metrics.{name}``" + (" as a (phi, theta, Zc) tuple" if per_axis else "")
    )


@dataclass(frozen=True)
class CaseMetrics:
    """The :class:`rps3_mj.sim.results.Metrics` of one case of the matrix (definitions
    there; the windows are the defaults, the steady window the second half of the run).

    Attributes:
        case: the run.
        metrics: its metrics.
        late_peak_force: largest ``|F_i|`` after the first :data:`REACHING_PHASE_S` of the run
            (N); NaN if not computed.

    Every field of :class:`~rps3_mj.sim.results.Metrics` reads through, per-axis values as
    tuples (phi, theta, Zc): ``status``, ``duration``, ``rms``, ``rms_steady``,
    ``peak_steady``, ``steady_error``, ``reaching_time``, ``band``, ``peak_force``,
    ``peak_force_time``, ``rms_force``, ``chattering``, ``steady_start``, ``final_start``,
    ``reach`` and ``converged``.
    """

    case: Case
    metrics: Metrics
    late_peak_force: float = math.nan

    status = _through("status")
    duration = _through("duration")
    rms = _through("rms", per_axis=True)
    rms_steady = _through("rms_steady", per_axis=True)
    peak_steady = _through("peak_steady", per_axis=True)
    steady_error = _through("steady_error", per_axis=True)
    reaching_time = _through("reaching_time", per_axis=True)
    band = _through("band", per_axis=True)
    peak_force = _through("peak_force")
    peak_force_time = _through("peak_force_time")
    rms_force = _through("rms_force")
    chattering = _through("chattering")
    steady_start = _through("steady_start")
    final_start = _through("final_start")
    reach = _through("reach")
    converged = _through("converged")

    def to_dict(self) -> dict:
        """Flat JSON/CSV-ready dict (per-axis values as ``<name>_<axis>``)."""
        c = self.case
        out: dict = {
            "case": c.key,
            "plant": c.plant.value,
            "sensor": c.sensor.value,
            "scenario": c.scenario,
            "controller": c.controller_label,
            "status": self.status,
            "duration_s": self.duration,
        }
        for name in ("rms", "rms_steady", "peak_steady", "steady_error", "reaching_time"):
            for ax, v in zip(X_NAMES, getattr(self, name), strict=True):
                out[f"{name}_{ax}"] = v
        out.update(
            reach_s=self.reach,
            peak_force_N=self.peak_force,
            peak_force_time_s=self.peak_force_time,
            peak_force_after_reaching_N=self.late_peak_force,
            rms_force_N=self.rms_force,
            chattering_N_per_s=self.chattering,
            converged=self.converged,
        )
        return out


def case_metrics(
    case: Case,
    result: Result,
    *,
    steady_fraction: float = STEADY_FRACTION,
    final_fraction: float = FINAL_FRACTION,
) -> CaseMetrics:
    """:func:`rps3_mj.sim.results.metrics` of one run with its scenario's reaching band.

    Args:
        case: the run's case (its scenario gives the reaching band).
        result: its result (:func:`run_case` records the requested duration, which sets the
            windows).
        steady_fraction, final_fraction: the steady and final windows as fractions of the
            requested duration, in (0, 1].

    Raises:
        ValueError: a fraction outside (0, 1], or a result with fewer than 2 samples.
    """
    if len(result) < 2:
        raise ValueError(f"result of {case.key} has {len(result)} samples; need at least 2")
    late = result.t >= result.t[0] + REACHING_PHASE_S - 1e-12
    return CaseMetrics(
        case,
        metrics(
            result,
            case.build().reach_band,
            steady_fraction=steady_fraction,
            final_fraction=final_fraction,
        ),
        late_peak_force=float(np.max(np.abs(result.F[late]))) if np.any(late) else math.nan,
    )


def believed_error(
    case: Case, result: Result, *, every: int = 10
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """What an encoder-sensing controller believes: forward kinematics of the recorded leg
    lengths with the CONTROLLER's parameters, against the true state.

    The result only records the true state (``x``) and the leg lengths (``l``); this redoes
    the controller's estimate ``x_est = FK(l; controller params)`` every ``every`` samples
    (Newton from the true x, as the plant does from its last estimate).

    Args:
        case: the case (its scenario gives the controller's parameters).
        result: its result.
        every: subsampling stride (samples).

    Returns:
        t (n,) (s); believed error ``x_est - x_ref`` (n, 3); estimation bias ``x_est - x``
        (n, 3) (rad, rad, m). For the pose sensor the bias is 0 by construction.
    """
    if not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every!r}")
    idx = np.arange(0, len(result), every)
    t = result.t[idx]
    if case.sensor is Sensor.POSE:
        return t, result.e[idx].copy(), np.zeros((idx.size, 3))
    believed = case.build().controller_params
    est = np.empty((idx.size, 3))
    guess = result.x[idx[0]]
    for j, k in enumerate(idx):
        try:
            est[j], _ = kin.task_from_legs(result.l[k], np.zeros(3), believed, guess)
        except ForwardKinematicsError:
            est[j] = np.nan
            continue
        guess = est[j]
    return t, est - result.x_ref[idx], est - result.x[idx]


# --------------------------------------------------------------------------------------------
# claims
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClaimCheck:
    """One of the paper's claims, measured.

    Attributes:
        claim: identifier, e.g. ``"a"``, ``"d.angles"``, ``"f.geometric.encoders"``.
        plant: the plant the numbers come from (``"mujoco"`` / ``"analytic"``).
        statement: what the paper says (and the criterion used, in words).
        holds: True / False; None if a run it needs is missing.
        numbers: the measured values behind the verdict (SI, rad).
        detail: one or two sentences: the verdict's reason, and why where it fails.
        source: ``"paper"`` (the paper's own statement, under the conditions of its figures)
            or ``"extension"`` (a condition or reading the paper does not state, e.g. leg
            encoders: the paper's figs. 16-17 imply the true pose).
        failure: for a claim that does not hold, what it is about: ``"gains"`` (not
            reproduced with the scenario's gains; other gains may reproduce it) or
            ``"method"`` (no choice of gains changes it); ``""`` otherwise.
    """

    claim: str
    plant: str
    statement: str
    holds: bool | None
    numbers: Mapping[str, float] = field(default_factory=dict)
    detail: str = ""
    source: str = "paper"
    failure: str = ""

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {self.source!r}")
        if self.failure not in ("", *FAILURES):
            raise ValueError(f"failure must be '' or one of {FAILURES}, got {self.failure!r}")

    @property
    def verdict(self) -> str:
        """``"holds"``, ``"not reproduced with these gains"`` (fails, ``failure="gains"``),
        ``"does not hold"`` or ``"not run"``."""
        if self.holds is False and self.failure == "gains":
            return "not reproduced with these gains"
        return {True: "holds", False: "does not hold", None: "not run"}[self.holds]

    def to_dict(self) -> dict:
        return {
            "claim": self.claim,
            "plant": self.plant,
            "source": self.source,
            "statement": self.statement,
            "verdict": self.verdict,
            "holds": self.holds,
            "failure": self.failure,
            "numbers": {k: _json_float(v) for k, v in self.numbers.items()},
            "detail": self.detail,
        }


#: :attr:`ClaimCheck.source` values.
SOURCES = ("paper", "extension")
#: :attr:`ClaimCheck.failure` values (what a claim that does not hold is about).
FAILURES = ("gains", "method")


def _json_float(v: float) -> float | str:
    v = float(v)
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")


def _mm(v: float) -> str:
    return f"{1e3 * v:.3g} mm"


def _mrad(v: float) -> str:
    return f"{1e3 * v:.3g} mrad"


def _ax(values: Sequence[float]) -> str:
    """phi/theta in mrad, Zc in mm."""
    return f"phi {_mrad(values[0])}, theta {_mrad(values[1])}, Zc {_mm(values[2])}"


class _Lookup:
    """Find the metrics of a case of one plant."""

    def __init__(self, rows: Mapping[Case, CaseMetrics], plant: Plant) -> None:
        self.rows, self.plant = rows, plant

    def __call__(
        self,
        label: str,
        controller: str,
        sensor: Sensor = Sensor.POSE,
        switching: Switching | None = None,
    ) -> CaseMetrics | None:
        return self.rows.get(Case(label, controller, self.plant, sensor, switching))


def _check(
    get: _Lookup,
    claim: str,
    holds: bool | None,
    numbers: Mapping[str, float],
    detail: str,
    *,
    statement: str | None = None,
    source: str = "paper",
    fails: str = "",
) -> ClaimCheck:
    """The :class:`ClaimCheck` of ``claim`` on ``get``'s plant (statement: ``STATEMENTS[claim]``
    unless given); ``fails`` is its ``failure`` when it does not hold."""
    statement = STATEMENTS[claim] if statement is None else statement
    failure = "" if holds else fails
    return ClaimCheck(claim, get.plant.value, statement, holds, numbers, detail, source, failure)


def _missing(
    get: _Lookup, claim: str, *, statement: str | None = None, source: str = "paper"
) -> ClaimCheck:
    """A check whose runs are not in the matrix (``holds=None``)."""
    detail = "a run this check needs was not in the matrix"
    return _check(get, claim, None, {}, detail, statement=statement, source=source)


# The paper's claims and the criteria used, as written in the tables (``{...}``: filled in per
# run). Keys are claim ids; (f) and (g) are templates over the uncertainty / run label.
STATEMENTS: dict[str, str] = {
    "a": "(a) Without disturbance and uncertainty both controllers converge to the reference "
    "(figs. 4-6). Criterion: each reaches the band (2 mrad, 2 mrad, 1 mm) on every axis "
    "and stays in it over the steady window.",
    "b": "(b) From the large initial off-track SMC reaches the reference faster than FL "
    "(figs. 4-6). Criterion: SMC's reaching time (slowest axis) < FL's.",
    "c": "(c) SMC's actuator forces are lower than FL's (figs. 7-9, conclusion). Criterion: "
    "SMC's peak |F_i| < FL's in the nominal run; also counted over all pose-sensor "
    "scenarios.",
    "c.run": "(c, over the run) SMC's actuator forces are lower than FL's beyond the initial "
    "instant (our reading of figs. 7-9 and the conclusion). Criterion: SMC's RMS |F| over "
    "the run and its peak |F_i| after the first {after:g} s are both below FL's in the "
    "nominal run.",
    "intro": "(intro) Disturbances do not affect the performance of the FL controller "
    "(introduction). Criterion: under the 100 N step and the 1 Hz, 100 N sine (exact "
    "model) FL stays inside the reaching band (2 mrad, 2 mrad, 1 mm) on every axis over "
    "the steady window.",
    "d": "(d) Under the 100 N step FL leaves a remarkable steady-state Zc error, SMC does not "
    "(fig. 12). Criterion: FL's |steady-state Zc error| exceeds the 1 mm band, SMC's is "
    "within it.",
    "d'": "(d') Under the step FL's steady-state phi, theta errors are smaller than SMC's "
    "(figs. 10-11). Criterion: FL's |steady-state error| < SMC's on phi and on theta.",
    "e": "(e) Under the 1 Hz, 100 N sinusoidal disturbance SMC tracks phi, theta and Zc more "
    "accurately than FL (figs. 13-15). Criterion: SMC's steady RMS error < FL's on "
    "every axis.",
    "f": "(f) With {names} parameter errors ({sense}) FL degrades and SMC stays accurate "
    "(figs. 16-18). Criterion, on the TRUE error: FL's steady RMS error grows >= 10x over "
    "its nominal value on some axis, and SMC stays within the reaching band over the "
    "steady window on every axis.",
    "f'": "(f') FL's degradation comes especially from the geometric parameters (figs. 16-17). "
    "Criterion (pose sensing): FL's steady RMS phi and theta errors are larger with the "
    "geometric-only than with the inertial-only errors.",
    "f''": "(f'') The geometric errors hardly affect FL's Zc tracking; its Zc error stays "
    "short (fig. 18). Criterion (pose sensing): FL's steady RMS Zc error within the "
    "1 mm band with geometric-only errors, and with all of Table 1's.",
    "g": "(g) The sign function makes the SMC chatter; saturation and sigmoid reduce it "
    "(section 3, '{label}' run). Criterion: the total variation of F per second "
    "(steady window) with sign is >= 10x that with saturation and with sigmoid.",
}

# What was measured, per claim (``{...}`` filled with formatted numbers: ``_mm``/``_mrad``/
# ``_ax`` strings or floats with their format).
DETAILS: dict[str, str] = {
    "a": "SMC reaches the band at {smc_reach:.3f} s and then stays within {smc_peak}; FL at "
    "{fl_reach:.3f} s, within {fl_peak}.",
    "b": "SMC/FL reaching times: {per_axis}; slowest axis {smc_reach:.3f} s vs {fl_reach:.3f} s "
    "({faster:.0f}% faster). Both share the slope 15 1/s (SMC gamma, FL double pole); the "
    "SMC's lead comes from its reaching terms eta s + eps sw(s).",
    "c": "Peak |F|: SMC {smc_peak:.0f} N (at t = {smc_t:.3f} s) vs FL {fl_peak:.0f} N (at "
    "t = {fl_t:.3f} s); RMS {smc_rms:.0f} vs {fl_rms:.0f} N; SMC's peak is lower in "
    "{lower} of {compared} scenarios. At the initial off-track FL commands |e_ddot*| = "
    "Kp |e(0)| = ({fl0[0]:.3g}, {fl0[1]:.3g}, {fl0[2]:.3g}), the SMC beta |e(0)| + eps = "
    "({smc0[0]:.3g}, {smc0[1]:.3g}, {smc0[2]:.3g}) (rad/s^2, rad/s^2, m/s^2).",
    "d": "Steady-state Zc error: FL {fl} (f_Z/Kp predicts {fl_pred}), SMC {smc} "
    "(boundary-layer estimate f_Z Phi/(gamma eps) = {smc_pred}).{sign}",
    "d.sign": " With sign switching the SMC's offset is {offset} (no boundary layer, but the "
    "1 kHz sampled sign law chatters about s = 0 instead of sliding on it).",
    "d'": "Steady-state error FL vs SMC: phi {fl_phi} vs {smc_phi}, theta {fl_theta} vs "
    "{smc_theta} (steady RMS phi {fl_rms_phi} vs {smc_rms_phi}). The equal-leg "
    "disturbance acts on phi, theta only through the coupling of Mx^-1 J_x^T; against it "
    "FL has the stiffness Kp = {kp:g} 1/s^2, the SMC inside its boundary layer about "
    "eps/Phi gamma = {stiff:g} 1/s^2.",
    "c.run": "RMS |F| over the run: SMC {smc_rms:.1f} N vs FL {fl_rms:.1f} N; peak |F| after "
    "the first {after:g} s: SMC {smc_late:.1f} N vs FL {fl_late:.1f} N. After the reaching "
    "phase both track the same trajectory, which takes the same force (the inverse dynamics "
    "of the reference), so no control law uses much less there: SMC's lower force in (c) "
    "is the t = 0 peak only.",
    "intro": "Under the step FL's steady-state Zc error is {step_zc} (band {band}), under the "
    "sine its steady RMS error is {sine}: the disturbance passes to FL's error as f / Kp. "
    "(d) and (e) measure the same (the paper's own figs. 12 and 13-15 show it). With gains "
    "as stiff as the SMC's boundary layer (Kp = gamma eps / Phi) FL is inside the band, but "
    "saturates the 3000 N actuators from the initial off-track (docs/paper_reproduction.md, "
    "'Sensitivity').",
    "e": "Steady RMS error SMC: {smc}; FL: {fl} (FL/SMC {ratio}).",
    "f": "True steady RMS error SMC: {smc} (peak {smc_peak}); FL: {fl}, i.e. x{growth:.3g} its "
    "nominal error; FL {fl_in} the band (peak {fl_peak}).",
    "f.encoders": " Why the SMC fails: its FK with the wrong geometry misreads the pose by "
    "{bias} RMS (phi, theta); it drives the error it believes to ~0, so the true "
    "error is that bias, which no feedback on the encoders can remove. "
    "Leg-length differences are ~r x tilt, so FK with r_c reads the tilt r/r_c "
    "too large and the platform settles at r_c/r of the reference tilt: a true "
    "error of (1 - r_c/r) x {amp:g} rad = {peak} peak.",
    "f.fl_ok": " FL's error does not grow by an order of magnitude.",
    "f'": "FL steady RMS with geometric-only errors: {geo}; inertial-only: {ine}. The mass "
    "error mis-compensates gravity by {dm:.0f}%: a Zc offset of about "
    "(m - m_c) g / (m_c Kp) = {dz}.",
    "f''": "FL steady RMS Zc error: geometric-only {geo}, inertial-only {ine}, all of Table 1 "
    "{both}. The geometric part alone matches fig. 18; with the mass error included "
    "FL's Zc offset is {both}, not short.",
    "g": "Force total variation: sign {sign:.3g} N/s, saturation {sat:.3g} N/s, sigmoid "
    "{sig:.3g} N/s{fl}. Steady RMS error with sign: {sign_rms}; with saturation: "
    "{sat_rms} (the 1 kHz sampled sign law rattles around s = 0).",
    "g.fl": "; FL (no switching) {fl:.3g} N/s",
}

_UNCERTAINTY_NAMES = {
    "geometric": "geometric-only (R, r)",
    "inertial": "inertial-only (m_p, I)",
    "uncertain": "all of Table 1's",
}


def _per_controller(
    name: str, pairs: Sequence[tuple[str, CaseMetrics]], axes: Sequence[str] = X_NAMES
) -> dict[str, float]:
    """``{"<who>_<name>_<axis>": value}`` of the per-axis metric ``name``."""
    return {
        f"{who}_{name}_{ax}": v
        for who, m in pairs
        for ax, v in zip(axes, getattr(m, name), strict=False)  # axes may be a leading subset
    }


def _claim_nominal(get: _Lookup) -> list[ClaimCheck]:
    """Claims (a), (b), (c) and (c.run), on the nominal runs."""
    smc, fl = get("nominal", "smc"), get("nominal", "fl")
    if smc is None or fl is None:
        return [_missing(get, c) for c in "abc"]
    both = (("smc", smc), ("fl", fl))
    nums = {
        f"{c}_{q}_{ax}": v
        for c, m in both
        for q, vals in (("reach_s", m.reaching_time), ("peak_steady", m.peak_steady))
        for ax, v in zip(X_NAMES, vals, strict=True)
    }
    detail = DETAILS["a"].format(
        smc_reach=smc.reach,
        smc_peak=_ax(smc.peak_steady),
        fl_reach=fl.reach,
        fl_peak=_ax(fl.peak_steady),
    )
    out = [_check(get, "a", smc.converged and fl.converged, nums, detail)]
    nums = {
        f"{c}_reach_{ax}": v
        for c, m in both
        for ax, v in zip(X_NAMES, m.reaching_time, strict=True)
    }
    nums.update(smc_reach=smc.reach, fl_reach=fl.reach)
    per_axis = ", ".join(
        f"{ax} {a:.3f}/{b:.3f} s"
        for ax, a, b in zip(X_NAMES, smc.reaching_time, fl.reaching_time, strict=True)
    )
    detail = DETAILS["b"].format(
        per_axis=per_axis,
        smc_reach=smc.reach,
        fl_reach=fl.reach,
        faster=100 * (1 - smc.reach / fl.reach),
    )
    out.append(_check(get, "b", smc.reach < fl.reach, nums, detail))
    found = [(lab, get(lab, "smc"), get(lab, "fl")) for lab in SCENARIO_LABELS]
    pairs = [(lab, a, b) for lab, a, b in found if a is not None and b is not None]
    lower = [lab for lab, a, b in pairs if a.peak_force < b.peak_force]
    nums = {
        "smc_peak_force_N": smc.peak_force,
        "fl_peak_force_N": fl.peak_force,
        "smc_rms_force_N": smc.rms_force,
        "fl_rms_force_N": fl.rms_force,
        "scenarios_smc_lower": float(len(lower)),
        "scenarios_compared": float(len(pairs)),
        "smc_peak_force_time_s": smc.peak_force_time,
        "fl_peak_force_time_s": fl.peak_force_time,
    }
    sc = scenario("nominal")
    e0 = np.abs(np.asarray(sc.initial_offset))
    detail = DETAILS["c"].format(
        smc_peak=smc.peak_force,
        smc_t=smc.peak_force_time,
        fl_peak=fl.peak_force,
        fl_t=fl.peak_force_time,
        smc_rms=smc.rms_force,
        fl_rms=fl.rms_force,
        lower=len(lower),
        compared=len(pairs),
        fl0=np.asarray(sc.fl_gains.kp) * e0,
        smc0=np.asarray(sc.smc_gains.beta) * e0 + np.asarray(sc.smc_gains.eps),
    )
    out.append(_check(get, "c", smc.peak_force < fl.peak_force, nums, detail))
    st = STATEMENTS["c.run"].format(after=REACHING_PHASE_S)
    if not (math.isfinite(smc.late_peak_force) and math.isfinite(fl.late_peak_force)):
        return out + [_missing(get, "c.run", statement=st, source="extension")]
    nums = {
        "smc_rms_force_N": smc.rms_force,
        "fl_rms_force_N": fl.rms_force,
        "smc_peak_force_after_reaching_N": smc.late_peak_force,
        "fl_peak_force_after_reaching_N": fl.late_peak_force,
        "reaching_phase_s": REACHING_PHASE_S,
    }
    holds = smc.rms_force < fl.rms_force and smc.late_peak_force < fl.late_peak_force
    detail = DETAILS["c.run"].format(
        smc_rms=smc.rms_force,
        fl_rms=fl.rms_force,
        smc_late=smc.late_peak_force,
        fl_late=fl.late_peak_force,
        after=REACHING_PHASE_S,
    )
    return out + [
        _check(get, "c.run", holds, nums, detail, statement=st, source="extension", fails="method")
    ]


def _claim_intro(get: _Lookup) -> list[ClaimCheck]:
    """The introduction's "disturbances do not affect the performance of the FL controller"."""
    step, sine = get("step", "fl"), get("sine", "fl")
    if step is None or sine is None:
        return [_missing(get, "intro")]
    nums = {"fl_step_steady_error_Zc_m": step.steady_error[2], "band_Zc_m": step.band[2]}
    nums.update(_per_controller("rms_steady", (("fl_sine", sine),)))
    nums.update(_per_controller("peak_steady", (("fl_step", step), ("fl_sine", sine))))
    holds = step.converged and sine.converged
    detail = DETAILS["intro"].format(
        step_zc=_mm(step.steady_error[2]), band=_mm(step.band[2]), sine=_ax(sine.rms_steady)
    )
    return [_check(get, "intro", holds, nums, detail, fails="gains")]


def _claim_d(get: _Lookup) -> list[ClaimCheck]:
    smc, fl = get("step", "smc"), get("step", "fl")
    if smc is None or fl is None:
        return [_missing(get, "d"), _missing(get, "d'")]
    sc = scenario("step")
    f_m = sc.perturbation_bound()
    kp = np.asarray(sc.fl_gains.kp)
    g = sc.smc_gains
    smc_pred = f_m[2] * g.boundary[2] / (g.gamma[2] * g.eps[2])
    nums = {
        "fl_steady_error_Zc_m": fl.steady_error[2],
        "smc_steady_error_Zc_m": smc.steady_error[2],
        "band_Zc_m": fl.band[2],
        "fl_predicted_f_Z_over_Kp_m": f_m[2] / kp[2],
        "smc_predicted_f_Z_Phi_over_gamma_eps_m": smc_pred,
    }
    sign = get("step", "smc", switching=Switching.SIGN)
    extra = ""
    if sign is not None:
        nums["smc_sign_steady_error_Zc_m"] = sign.steady_error[2]
        extra = DETAILS["d.sign"].format(offset=_mm(abs(sign.steady_error[2])))
    holds = abs(fl.steady_error[2]) > fl.band[2] and abs(smc.steady_error[2]) <= smc.band[2]
    detail = DETAILS["d"].format(
        fl=_mm(fl.steady_error[2]),
        fl_pred=_mm(f_m[2] / kp[2]),
        smc=_mm(smc.steady_error[2]),
        smc_pred=_mm(smc_pred),
        sign=extra,
    )
    out = [_check(get, "d", holds, nums, detail)]
    both = (("smc", smc), ("fl", fl))
    nums2 = _per_controller("steady_error", both, X_NAMES[:2])
    nums2.update(_per_controller("rms_steady", both, X_NAMES[:2]))
    holds2 = all(abs(fl.steady_error[k]) < abs(smc.steady_error[k]) for k in (0, 1))
    detail2 = DETAILS["d'"].format(
        fl_phi=_mrad(fl.steady_error[0]),
        smc_phi=_mrad(smc.steady_error[0]),
        fl_theta=_mrad(fl.steady_error[1]),
        smc_theta=_mrad(smc.steady_error[1]),
        fl_rms_phi=_mrad(fl.rms_steady[0]),
        smc_rms_phi=_mrad(smc.rms_steady[0]),
        kp=kp[0],
        stiff=g.eps[0] / g.boundary[0] * g.gamma[0],
    )
    # a failure is the gains': the stiffness ratio above is theirs
    return out + [_check(get, "d'", holds2, nums2, detail2, fails="gains")]


def _claim_e(get: _Lookup) -> list[ClaimCheck]:
    smc, fl = get("sine", "smc"), get("sine", "fl")
    if smc is None or fl is None:
        return [_missing(get, "e")]
    nums = _per_controller("rms_steady", (("smc", smc), ("fl", fl)))
    holds = all(a < b for a, b in zip(smc.rms_steady, fl.rms_steady, strict=True))
    ratio = ", ".join(
        f"{ax} x{b / a:.3g}" if a > 0 else f"{ax} -"
        for ax, a, b in zip(X_NAMES, smc.rms_steady, fl.rms_steady, strict=True)
    )
    detail = DETAILS["e"].format(smc=_ax(smc.rms_steady), fl=_ax(fl.rms_steady), ratio=ratio)
    return [_check(get, "e", holds, nums, detail)]


def _claim_f(get: _Lookup, bias: Mapping[Case, float]) -> list[ClaimCheck]:
    sensors = (Sensor.POSE, Sensor.ENCODERS) if get.plant is Plant.MUJOCO else (Sensor.POSE,)
    out = [
        _claim_f_case(get, bias, label, sensor) for sensor in sensors for label in _UNCERTAIN_LABELS
    ]
    return out + _claim_f_geometric(get)


def _claim_f_case(
    get: _Lookup, bias: Mapping[Case, float], label: str, sensor: Sensor
) -> ClaimCheck:
    """Claim (f) for one uncertainty case and sensor: SMC stays in its band while FL's steady
    error grows (>= 10x its nominal one)."""
    fl_nom = get("nominal", "fl")
    sense = (
        ("pose sensor" if get.plant is Plant.MUJOCO else "true state")
        if sensor is Sensor.POSE
        else "leg encoders + the controller's FK"
    )
    cid = f"f.{label}.{sensor.value}"
    st = STATEMENTS["f"].format(names=_UNCERTAINTY_NAMES[label], sense=sense)
    smc, fl = get(label, "smc", sensor), get(label, "fl", sensor)
    source = "extension" if sensor is Sensor.ENCODERS else "paper"
    if smc is None or fl is None or fl_nom is None:
        return _missing(get, cid, statement=st, source=source)
    growth = [
        a / b if b > 0 else math.inf for a, b in zip(fl.rms_steady, fl_nom.rms_steady, strict=True)
    ]
    fl_degrades = max(growth) >= 10.0
    smc_ok = smc.status == "ok" and all(
        p <= b for p, b in zip(smc.peak_steady, smc.band, strict=True)
    )
    nums = _per_controller("rms_steady", (("smc", smc), ("fl", fl)))
    nums.update(_per_controller("peak_steady", (("smc", smc),)))
    nums.update({f"fl_growth_{ax}": v for ax, v in zip(X_NAMES, growth, strict=True)})
    detail = DETAILS["f"].format(
        smc=_ax(smc.rms_steady),
        smc_peak=_ax(smc.peak_steady),
        fl=_ax(fl.rms_steady),
        growth=max(growth),
        fl_in="stays inside" if fl.converged else "leaves",
        fl_peak=_ax(fl.peak_steady),
    )
    b = bias.get(Case(label, "smc", get.plant, sensor))
    if b is not None and sensor is Sensor.ENCODERS:
        nums["smc_fk_bias_rms_angles_rad"] = b
        if not smc_ok:
            sc = scenario(label)
            shrink = 1.0 - sc.controller_params.r / sc.plant_params.r
            amp = max(sc.reference.amplitude[:2])
            detail += DETAILS["f.encoders"].format(bias=_mrad(b), amp=amp, peak=_mrad(shrink * amp))
    if not fl_degrades:
        detail += DETAILS["f.fl_ok"]
    nums["fl_inside_band"] = float(fl.converged)
    holds = fl_degrades and smc_ok
    # a sensing bias no feedback removes (encoders), or FL not degrading: not the gains
    return _check(get, cid, holds, nums, detail, statement=st, source=source, fails="method")


def _claim_f_geometric(get: _Lookup) -> list[ClaimCheck]:
    """Claims (f') "especially through the geometric parameters" (figs. 16-17) and (f'') fig.
    18's remark on FL's Zc error."""
    geo, ine, both = get("geometric", "fl"), get("inertial", "fl"), get("uncertain", "fl")
    if geo is None or ine is None or both is None:
        return [_missing(get, "f'"), _missing(get, "f''")]
    nums = _per_controller("rms_steady", (("fl_geometric", geo), ("fl_inertial", ine)))
    holds = all(geo.rms_steady[k] > ine.rms_steady[k] for k in (0, 1))
    sc = scenario("inertial")
    m_c, m_true = sc.controller_params.m_p, sc.plant_params.m_p
    dz = (m_true - m_c) * sc.plant_params.g / (m_c * sc.fl_gains.kp[2])
    nums["fl_gravity_offset_prediction_m"] = dz
    detail = DETAILS["f'"].format(
        geo=_ax(geo.rms_steady), ine=_ax(ine.rms_steady), dm=100 * (1.0 - m_c / m_true), dz=_mm(dz)
    )
    out = [_check(get, "f'", holds, nums, detail)]
    nums2 = {
        "fl_geometric_rms_steady_Zc_m": geo.rms_steady[2],
        "fl_uncertain_rms_steady_Zc_m": both.rms_steady[2],
        "fl_inertial_rms_steady_Zc_m": ine.rms_steady[2],
        "band_Zc_m": geo.band[2],
    }
    holds2 = geo.rms_steady[2] <= geo.band[2] and both.rms_steady[2] <= both.band[2]
    detail2 = DETAILS["f''"].format(
        geo=_mm(geo.rms_steady[2]), ine=_mm(ine.rms_steady[2]), both=_mm(both.rms_steady[2])
    )
    # FL's Zc offset is the gravity mis-compensation over Kp: a matter of FL's gain
    return out + [_check(get, "f''", holds2, nums2, detail2, fails="gains")]


def _claim_g(get: _Lookup) -> list[ClaimCheck]:
    out = []
    for label in ("nominal", "step"):
        st = STATEMENTS["g"].format(label=label)
        sat = get(label, "smc")
        sgn = get(label, "smc", switching=Switching.SIGN)
        sig = get(label, "smc", switching=Switching.SIGMOID)
        fl = get(label, "fl")
        if sat is None or sgn is None or sig is None:
            out.append(_missing(get, f"g.{label}", statement=st))
            continue
        nums = {
            "sign_chattering_N_per_s": sgn.chattering,
            "saturation_chattering_N_per_s": sat.chattering,
            "sigmoid_chattering_N_per_s": sig.chattering,
        }
        nums.update(
            _per_controller("rms_steady", (("sign", sgn), ("saturation", sat), ("sigmoid", sig)))
        )
        ref = ""
        if fl is not None:
            nums["fl_chattering_N_per_s"] = fl.chattering
            ref = DETAILS["g.fl"].format(fl=fl.chattering)
        holds = sgn.chattering >= 10.0 * max(sat.chattering, sig.chattering)
        detail = DETAILS["g"].format(
            sign=sgn.chattering,
            sat=sat.chattering,
            sig=sig.chattering,
            fl=ref,
            sign_rms=_ax(sgn.rms_steady),
            sat_rms=_ax(sat.rms_steady),
        )
        out.append(_check(get, f"g.{label}", holds, nums, detail, statement=st))
    return out


def check_claims(
    rows: Mapping[Case, CaseMetrics], *, fk_bias: Mapping[Case, float] | None = None
) -> tuple[ClaimCheck, ...]:
    """The paper's claims (a)-(g), per plant present in ``rows``.

    Args:
        rows: metrics per case (e.g. of :func:`standard_cases`); a claim whose runs are
            missing is reported with ``holds=None``.
        fk_bias: optional RMS (phi, theta) estimation bias (rad) per encoder case, from
            :func:`believed_error`, used to explain claim (f) with encoders.

    Returns:
        The checks, plant by plant (MuJoCo first), claims in order a, b, c, c.run, d, d', e,
        intro, f..., g.
    """
    plants = [p for p in (Plant.MUJOCO, Plant.ANALYTIC) if any(c.plant is p for c in rows)]
    out: list[ClaimCheck] = []
    for plant in plants:
        get = _Lookup(rows, plant)
        for fn in (_claim_nominal, _claim_d, _claim_e, _claim_intro):
            out += fn(get)
        out += _claim_f(get, fk_bias or {})
        out += _claim_g(get)
    return tuple(out)


# --------------------------------------------------------------------------------------------
# all together
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Reproduction:
    """The whole reproduction.

    Attributes:
        results: ``{case: result}``.
        metrics: ``{case: metrics}``, same order.
        fk_bias: RMS (phi, theta) FK bias (rad) over the steady window, per encoder case.
        claims: the claim checks.
        wall_time: seconds the runs took.
    """

    results: Mapping[Case, Result]
    metrics: Mapping[Case, CaseMetrics]
    fk_bias: Mapping[Case, float]
    claims: tuple[ClaimCheck, ...]
    wall_time: float


def reproduce(
    plants: Iterable[Plant | str] = (Plant.MUJOCO,),
    *,
    duration: float | None = None,
    workers: int = 1,
    cases: Sequence[Case] | None = None,
    progress: Callable[[int, int, Case], None] | None = None,
) -> Reproduction:
    """Run the matrix, compute its metrics, the encoder FK bias and the claim checks.

    Args:
        plants: plants of the standard matrix (ignored when ``cases`` is given).
        duration: simulated time per run (s); default the scenarios' 10 s.
        workers: worker processes for the runs.
        cases: an explicit matrix instead of :func:`standard_cases`.
        progress: ``progress(done, total, case)`` per finished run.
    """
    import time

    t0 = time.perf_counter()
    todo = tuple(cases) if cases is not None else standard_cases(plants)
    results = run_cases(todo, duration=duration, workers=workers, progress=progress)
    rows = {c: case_metrics(c, r) for c, r in results.items()}
    bias: dict[Case, float] = {}
    for c, r in results.items():
        if c.sensor is Sensor.ENCODERS:
            t, _, b = believed_error(c, r)
            sel = t >= rows[c].steady_start - 1e-12
            bias[c] = float(np.sqrt(np.nanmean(b[sel, :2] ** 2))) if np.any(sel) else math.nan
    claims = check_claims(rows, fk_bias=bias)
    return Reproduction(
        results=results,
        metrics=rows,
        fk_bias=bias,
        claims=claims,
        wall_time=time.perf_counter() - t0,
    )
