"""The study spec of a Monte-Carlo / parameter sweep: a TOML file read with :mod:`tomllib`.

A spec names a base scenario (any :func:`rps3_mj.studies.scenarios.get` name) and says what to
vary around it. Sections and keys (every other key is an error naming it):

``[study]``
    ``name`` (str), ``scenario`` (str, default ``"nominal"``), ``controllers`` (list of
    :data:`~rps3_mj.sim.scenario.CONTROLLER_NAMES`, default ``["smc", "fl"]``), ``plant`` (``"analytic"``/``"mujoco"``), ``sensor``
    (``"pose"``/``"encoders"``), ``duration`` (s), ``samples`` (draws per grid point), ``seed``
    (int >= 0), ``chunk`` (runs per chunk; default: chosen when the study starts from the
    run count, the plant and the worker count, see
    :func:`rps3_mj.studies.robustness.execute.auto_chunk`, and kept in the output folder
    for every resume), ``band`` (3 values: the success band on
    (phi, theta, Zc) (rad, rad, m), default the scenario's reaching band), ``steady_fraction``
    (the final fraction of the run the steady metrics use, default 0.5).
``[plant]``
    the simulated manipulator: ``R``, ``r`` (m), ``m_p`` (kg), ``Ixx``, ``Iyy``, ``Izz``
    (kg m^2), each a :class:`Dist` around the scenario's plant value; ``I``, a relative
    :class:`Dist` scaling all three inertias together (independent inertia draws break the
    triangle inequality of the paper's flat platform, Izz = Ixx + Iyy, half of the time:
    such draws are recorded as infeasible). Every value must be > 0: a fixed or uniform
    :class:`Dist` that allows a value <= 0 anywhere, or a normal one whose mean is <= 0, is
    refused (a normal's tail below 0 gives infeasible runs).
``[mismatch]``
    the controller's model relative to the plant, per parameter (same names): the controller
    believes ``plant * k * (1 + scale * delta)`` with ``k`` the scenario's own controller/plant
    ratio (1 except for the ``uncertain`` scenarios) and ``delta`` a relative :class:`Dist`
    (a number: a fixed relative offset); ``I`` as for the plant; ``scale`` (>= 0, default 1)
    multiplies every delta.
``[disturbance]``
    ``kind`` (``"none"``/``"step"``/``"sine"``), ``amplitude`` (N), ``frequency`` (Hz),
    ``onset`` (s), each a :class:`Dist`; ``channel`` (3 leg weights). Default: the scenario's.
``[initial_offset]``
    ``phi``, ``theta`` (rad), ``Zc`` (m): x(0) - x_r(0), each an absolute :class:`Dist`.
``[noise]``
    white measurement noise, Gaussian, independent per sample and axis:
    ``pose_std``, ``pose_rate_std`` (3 values or one: rad, rad, m and per s) on the pose
    sensor; ``encoder_std`` (m), ``encoder_rate_std`` (m/s) on the leg encoders.
``[gains.fl]`` / ``[gains.smc]``
    ``omega`` (FL double pole, 1/s) or ``kp``, ``kd``; SMC ``gamma``, ``eta``, ``beta``,
    ``eps``, ``boundary`` (scalars or 3 values) and ``switching``. Default: the scenario's.
``[implementation]``
    the implementation effects of every run (:class:`rps3_mj.sim.effects.Implementation`):
    ``control_period``, ``delay`` (s, whole plant steps), ``actuator_bandwidth`` (Hz),
    ``force_rate_limit`` (N/s), ``encoder_resolution`` (m; with ``study.sensor =
    "encoders"``); refused as ``rps3 simulate`` refuses its options (the message names
    ``implementation.<key>``). Noise is the ``[noise]`` section's; default: none.
``[grid]``
    ``"section.key" = [values]``: a full-factorial grid over any of the scalar keys above
    (e.g. ``"mismatch.scale" = [0, 1, 2]``, ``"gains.fl.omega" = [10, 15, 20]``,
    ``"gains.fli.ki" = [0, 1000, 3375]``,
    ``"study.sensor" = ["pose", "encoders"]``); ``samples`` draws are made at every point;
    at most :data:`MAX_GRID_POINTS` points.

A :class:`Dist` is written as a number (fixed), or a table
``{dist = "uniform", low = a, high = b}`` / ``{dist = "normal", mean = m, std = s}`` (absolute)
or ``{dist = "uniform"|"normal", spread = s}`` (relative: ``base * (1 + u)``,
``u ~ U(-s, s)`` or ``N(0, s)``; for ``[mismatch]`` the draw is delta itself, and ``bias``
adds a fixed relative offset).

Errors are :class:`SpecError` (a ``ValueError``) with one line naming the key.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rps3_mj.control.controllers import FLGains, SMCGains, Switching
from rps3_mj.control.integral_action import FLI_GAINS, SMC_I_GAINS, FLIGains, SMCIGains
from rps3_mj.control.pid import PID_GAINS, PIDGains
from rps3_mj.control.super_twisting import STA_GAINS, STAGains
from rps3_mj.model.kinematics import X_NAMES, X_UNITS
from rps3_mj.sim.effects import Implementation
from rps3_mj.sim.scenario import CONTROLLER_NAMES, Scenario
from rps3_mj.studies import scenarios

__all__ = [
    "DEFAULT_CHUNK",
    "INERTIA_KEY",
    "MAX_GRID_POINTS",
    "PARAM_NAMES",
    "PARAM_UNITS",
    "Dist",
    "PointSpec",
    "SpecError",
    "StudySpec",
    "load_spec",
    "parse_spec",
    "steady_column",
]

#: The uncertain parameters of the manipulator, in draw order, and their units.
PARAM_NAMES = ("R", "r", "m_p", "Ixx", "Iyy", "Izz")
#: A relative factor common to Ixx, Iyy, Izz (keeps the triangle inequality of the principal
#: inertias: the paper's platform has Izz = Ixx + Iyy exactly, so independent inertia errors
#: make half the draws non-physical).
INERTIA_KEY = "I"
PARAM_UNITS = {"R": "m", "r": "m", "m_p": "kg", "Ixx": "kgm2", "Iyy": "kgm2", "Izz": "kgm2"}
#: Runs per chunk of a spec without ``study.chunk`` until the runner chooses (the size of
#: before the choice became automatic; also what a folder from then has stored).
DEFAULT_CHUNK = 20

#: Grid points a spec may have: each is parsed and validated before anything runs (1.5 ms
#: a point measured under load, so at most ~15 s).
MAX_GRID_POINTS = 10_000

_STUDY_KEYS = {
    "name",
    "scenario",
    "controllers",
    "plant",
    "sensor",
    "duration",
    "samples",
    "seed",
    "chunk",
    "band",
    "steady_fraction",
}
_SECTIONS = {
    "study",
    "plant",
    "mismatch",
    "disturbance",
    "initial_offset",
    "noise",
    "gains",
    "implementation",
    "grid",
}
_DIST_KEYS = {"amplitude", "frequency", "onset"}
_NOISE_KEYS = {"pose_std", "pose_rate_std", "encoder_std", "encoder_rate_std"}
_FL_KEYS = {"omega", "kp", "kd"}
_SMC_KEYS = {"gamma", "eta", "beta", "eps", "boundary", "switching"}
#: Keys of ``[implementation]`` (the fields of :class:`rps3_mj.sim.effects.Implementation`
#: but the noise, which ``[noise]`` gives, and the seed, which the study's seed gives).
_IMPLEMENTATION_KEYS = {
    "control_period",
    "delay",
    "actuator_bandwidth",
    "force_rate_limit",
    "encoder_resolution",
}
#: ``[gains.<law>]`` of the controllers beyond the paper's two: the gains record, its default
#: and its keys (each one value or 3, per axis or per leg); the keys that may be 0.
_LAW_GAINS: dict[str, tuple[type, Any, tuple[str, ...], frozenset[str]]] = {
    "fli": (FLIGains, FLI_GAINS, ("kp", "kd", "ki"), frozenset({"ki"})),
    "pid": (PIDGains, PID_GAINS, ("kp", "ki", "kd"), frozenset({"ki"})),
    "sta": (STAGains, STA_GAINS, ("gamma", "k1", "k2"), frozenset()),
    "smc_i": (SMCIGains, SMC_I_GAINS, ("lam", "eta", "eps", "boundary"), frozenset()),
}
#: The keys a ``[grid]`` may sweep, per section (``gains.<law>`` a section of its own).
_GRID_KEYS: dict[str, set[str]] = {
    "study": _STUDY_KEYS - {"name", "samples", "seed", "chunk", "controllers"},
    "plant": {*PARAM_NAMES, INERTIA_KEY},
    "mismatch": {*PARAM_NAMES, "scale", INERTIA_KEY},
    "disturbance": _DIST_KEYS | {"kind"},
    "initial_offset": set(X_NAMES),
    "noise": _NOISE_KEYS,
    "implementation": _IMPLEMENTATION_KEYS,
    "gains.fl": _FL_KEYS,
    "gains.smc": _SMC_KEYS,
    **{f"gains.{law}": set(spec[2]) for law, spec in _LAW_GAINS.items()},
}


class SpecError(ValueError):
    """An invalid study spec; the message is one line that names the key."""


# --------------------------------------------------------------------------------------------
# distributions
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dist:
    """A scalar that is fixed or drawn.

    Attributes:
        kind: ``"fixed"``, ``"uniform"`` or ``"normal"``.
        relative: the draw is a relative deviation ``u`` (value = base (1 + u)) rather than
            the value itself.
        a, b: fixed: (value, -); uniform: (low, high), relative: (-spread, spread);
            normal: (mean, std), relative: (0, spread).
        bias: fixed relative offset added to a relative draw (mismatch only).
    """

    kind: str
    relative: bool = False
    a: float = 0.0
    b: float = 0.0
    bias: float = 0.0

    def bounds(self, base: float = 1.0) -> tuple[float, float]:
        """Smallest and largest possible value (normal: -inf, inf); a relative Dist is
        taken around ``base``."""
        if self.kind == "normal" and self.b > 0.0:
            return -math.inf, math.inf
        lo, hi = (self.a, self.a) if self.kind in ("fixed", "normal") else (self.a, self.b)
        if self.relative:
            return base * (1.0 + self.bias + lo), base * (1.0 + self.bias + hi)
        return lo, hi


@contextlib.contextmanager
def _as_spec_error(where: str) -> Iterator[None]:
    """A ``ValueError`` of the block (not already a SpecError) as a SpecError ``where: ...``."""
    try:
        yield
    except SpecError:
        raise
    except ValueError as exc:
        raise SpecError(f"{where}: {exc}") from None


def _num(value: Any, key: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"{key}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SpecError(f"{key}: must be finite, got {value!r}")
    if positive and v <= 0.0:
        raise SpecError(f"{key}: must be > 0, got {value!r}")
    if nonneg and v < 0.0:
        raise SpecError(f"{key}: must be >= 0, got {value!r}")
    return v


def _dist(value: Any, key: str, *, relative_only: bool = False) -> Dist:
    """Parse a number or a distribution table."""
    if not isinstance(value, dict):
        v = _num(value, key)
        return Dist("fixed", relative=True, bias=v) if relative_only else Dist("fixed", a=v)
    extra = set(value) - {"dist", "low", "high", "mean", "std", "spread", "bias"}
    if extra:
        raise SpecError(
            f"{key}.{sorted(extra)[0]}: unknown key (expected dist, low, high, "
            f"mean, std, spread, bias)"
        )
    kind = value.get("dist")
    if kind not in ("uniform", "normal"):
        raise SpecError(f"{key}.dist: expected 'uniform' or 'normal', got {kind!r}")
    bias = _num(value.get("bias", 0.0), f"{key}.bias")
    if "spread" in value:
        if {"low", "high", "mean", "std"} & set(value):
            raise SpecError(
                f"{key}: give either spread (relative) or low/high, mean/std (absolute), not both"
            )
        s = _num(value["spread"], f"{key}.spread")
        if s < 0.0:
            raise SpecError(f"{key}.spread: must be >= 0, got {value['spread']!r}")
        return Dist(kind, relative=True, a=-s if kind == "uniform" else 0.0, b=s, bias=bias)
    if relative_only:
        raise SpecError(f"{key}: a mismatch is relative: give spread (and optionally bias)")
    if "bias" in value:
        raise SpecError(f"{key}.bias: only for relative draws (with spread)")
    if kind == "uniform":
        if set(value) - {"dist", "low", "high"} or not {"low", "high"} <= set(value):
            raise SpecError(f"{key}: uniform needs low and high (or spread)")
        lo, hi = _num(value["low"], f"{key}.low"), _num(value["high"], f"{key}.high")
        if hi < lo:
            raise SpecError(f"{key}: high ({hi:g}) < low ({lo:g})")
        return Dist("uniform", a=lo, b=hi)
    if set(value) - {"dist", "mean", "std"} or not {"mean", "std"} <= set(value):
        raise SpecError(f"{key}: normal needs mean and std (or spread)")
    std = _num(value["std"], f"{key}.std")
    if std < 0.0:
        raise SpecError(f"{key}.std: must be >= 0, got {value['std']!r}")
    return Dist("normal", a=_num(value["mean"], f"{key}.mean"), b=std)


def _dist_or(
    table: dict, name: str, where: str, default: Dist, *, relative_only: bool = False
) -> Dist:
    """``table[name]`` parsed as a :class:`Dist` (key ``where.name``), else ``default``."""
    if name not in table:
        return default
    return _dist(table[name], f"{where}.{name}", relative_only=relative_only)


def _triple(value: Any, key: str, *, nonneg: bool = True) -> tuple[float, float, float]:
    vals = value if isinstance(value, list) else [value] * 3
    if len(vals) != 3:
        raise SpecError(f"{key}: expected one value or 3 (phi, theta, Zc), got {value!r}")
    return tuple(_num(v, key, nonneg=nonneg) for v in vals)  # type: ignore[return-value]


def _gain(value: Any, key: str) -> float | tuple[float, float, float]:
    if isinstance(value, list):
        return _triple(value, key)
    return _num(value, key, positive=True)


def _unit(unit: str) -> str:
    return f" {unit.replace('kgm2', 'kg m^2')}" if unit else ""


def _check_positive(d: Dist, base: float, key: str, name: str, unit: str) -> None:
    """Refuse a plant :class:`Dist` whose values can leave the physical domain (> 0): a
    fixed or uniform one anywhere in its support, a normal one (unbounded support) when its
    mean is outside (most of its draws would be impossible; the tail's draws are recorded
    as infeasible runs)."""
    if d.kind == "normal":
        mean = base * (1.0 + d.bias + d.a) if d.relative else d.a
        if mean <= 0.0:
            what = "impossible geometry" if name in ("R", "r") else "non-physical plant"
            raise SpecError(
                f"{key}: {what}: the distribution's mean is {name} = {mean:g}"
                f"{_unit(unit)} <= 0 (most draws impossible)"
            )
        return
    lo, _ = d.bounds(base)
    if lo <= 0.0:
        what = "impossible geometry" if name in ("R", "r") else "non-physical plant"
        raise SpecError(f"{key}: {what}: the distribution allows {name} = {lo:g}{_unit(unit)} <= 0")


# --------------------------------------------------------------------------------------------
# one grid point
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointSpec:
    """The study at one grid point: everything a run needs besides its random draws.

    Attributes:
        index: grid point index (0 without a grid).
        grid_values: ``{"section.key": value}`` of this point.
        scenario: the base scenario (its gains, reference, step sizes).
        plant_name, sensor: ``"analytic"``/``"mujoco"``, ``"pose"``/``"encoders"``.
        duration: simulated time (s).
        plant: per parameter (and ``"I"``), the plant's :class:`Dist` (absolute or relative
            to the scenario's plant value).
        mismatch: per parameter (and ``"I"``), the relative controller-vs-plant :class:`Dist`.
        mismatch_scale: multiplier of every mismatch delta.
        disturbance_kind, channel: disturbance shape; amplitude, frequency, onset: Dists.
        initial_offset: (phi, theta, Zc) Dists (rad, rad, m).
        noise: ``{"pose_std": (3,), "pose_rate_std": (3,), "encoder_std": (3,),
            "encoder_rate_std": (3,)}``.
        fl_gains, smc_gains: controller gains.
        law_gains: ``{name: gains record}`` of the other controllers (``fli``, ``pid``,
            ``sta``, ``smc_i``; each law's default unless ``[gains.<name>]`` says).
        band: (3,) success band (rad, rad, m); steady_fraction: steady window fraction.
        implementation: the implementation effects of every run of the point (``[implementation]``;
            default: none).
    """

    index: int
    grid_values: dict
    scenario: Scenario
    plant_name: str
    sensor: str
    duration: float
    plant: dict
    mismatch: dict
    mismatch_scale: float
    disturbance_kind: str
    channel: tuple[float, float, float]
    amplitude: Dist
    frequency: Dist
    onset: Dist
    initial_offset: tuple[Dist, Dist, Dist]
    noise: dict
    fl_gains: FLGains
    smc_gains: SMCGains
    band: tuple[float, float, float]
    steady_fraction: float
    law_gains: dict = field(default_factory=dict)
    implementation: Implementation = field(default_factory=Implementation)


@dataclass(frozen=True)
class StudySpec:
    """A parsed, validated study.

    Attributes:
        name: study name.
        controllers: the controllers run on every draw (same draw for each: paired).
        samples: draws per grid point; seed: the study's random seed.
        chunk: runs per chunk (the unit of work and of the store); when the spec does not
            say (``chunk_auto``), a provisional 20 until
            :func:`~rps3_mj.studies.robustness.execute.run_study` chooses it.
        grid: ``[(key, [values])]`` in file order.
        points: one :class:`PointSpec` per grid point (full factorial, last key fastest).
        raw: the spec as a plain dict (what the hash is computed from).
        text: the TOML text it was read from ('' when built from a dict).
        chunk_auto: the spec gives no ``study.chunk`` (the runner chooses it; the digest
            does not depend on it).
    """

    name: str
    controllers: tuple[str, ...]
    samples: int
    seed: int
    chunk: int
    grid: tuple[tuple[str, tuple], ...]
    points: tuple[PointSpec, ...]
    raw: dict = field(repr=False)
    text: str = field(default="", repr=False)
    chunk_auto: bool = False

    def with_chunk(self, chunk: int) -> StudySpec:
        """The same study in chunks of ``chunk`` runs (same digest: the runs do not depend
        on the chunking)."""
        if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
            raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
        return dataclasses.replace(self, chunk=chunk)

    @property
    def task_raw(self) -> dict:
        """The spec dict a worker parses to run chunks: ``raw`` with ``study.chunk`` set to
        this spec's chunk (so a chosen chunk size reaches the workers)."""
        if not self.chunk_auto:
            return self.raw
        out = dict(self.raw)
        out["study"] = dict(out.get("study", {}), chunk=self.chunk)
        return out

    @property
    def n_runs(self) -> int:
        """Total number of runs (points x samples x controllers)."""
        return len(self.points) * self.samples * len(self.controllers)

    @property
    def n_chunks(self) -> int:
        return -(-self.n_runs // self.chunk)

    def chunk_runs(self, k: int) -> range:
        """Run ids of chunk k."""
        return range(k * self.chunk, min(self.n_runs, (k + 1) * self.chunk))

    def run_address(self, run_id: int) -> tuple[int, int, int]:
        """(grid point, sample, controller index) of a run id."""
        if not 0 <= run_id < self.n_runs:
            raise ValueError(f"run id {run_id} outside 0..{self.n_runs - 1}")
        rest, c = divmod(run_id, len(self.controllers))
        p, s = divmod(rest, self.samples)
        return p, s, c

    @property
    def digest(self) -> str:
        """SHA-256 of the canonical JSON of the spec (what a store is keyed by)."""
        return hashlib.sha256(canonical_json(self.raw).encode()).hexdigest()


def steady_column(what: str, k: int) -> str:
    """The row column of the steady-window metric ``what`` (``"rms"``, ``"peak"``, ``"mean"``)
    on axis ``k`` of X_NAMES, e.g. ``rms_steady_phi_rad``."""
    return f"{what}_steady_{X_NAMES[k]}_{X_UNITS[k]}"


def canonical_json(raw: dict) -> str:
    """Canonical JSON of a spec dict (sorted keys, ints and floats kept apart)."""
    return json.dumps(raw, sort_keys=True, separators=(",", ":"))


def _check_keys(table: Any, allowed: set[str], where: str) -> dict:
    if not isinstance(table, dict):
        raise SpecError(f"{where}: expected a table, got {table!r}")
    for k in table:
        if k not in allowed:
            raise SpecError(
                f"{where}.{k}: unknown key (expected one of {', '.join(sorted(allowed))})"
            )
    return table


def _set_path(raw: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = raw
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise SpecError(f"grid.{key}: {p} is not a table")
    node[parts[-1]] = value


def _grid_key_ok(key: str) -> bool:
    section, _, name = key.rpartition(".")
    return name in _GRID_KEYS.get(section, ())


def _parse_point(raw: dict, index: int, grid_values: dict) -> PointSpec:
    """One grid point: each section's parser, in the order the sections are documented (the
    first problem found is the one reported)."""
    study = _parse_study(raw.get("study", {}))
    sc = study["scenario"]
    plant = _parse_plant(raw.get("plant", {}), sc)
    mismatch = _parse_mismatch(raw.get("mismatch", {}))
    disturbance = _parse_disturbance(raw.get("disturbance", {}), sc)
    offsets = _parse_initial_offset(raw.get("initial_offset", {}), sc)
    noise = _parse_noise(raw.get("noise", {}), study["sensor"])
    gains = _parse_gains(raw.get("gains", {}), sc)
    _check_fixed_plant(plant["plant"], sc)
    implementation = _parse_implementation(raw, sc, study["duration"], study["sensor"])
    return PointSpec(
        index=index,
        grid_values=grid_values,
        **study,
        **plant,
        **mismatch,
        **disturbance,
        initial_offset=offsets,
        noise=noise,
        **gains,
        implementation=implementation,
    )


def _parse_study(study: dict) -> dict[str, Any]:
    """``[study]``: the PointSpec fields scenario, plant_name, sensor, duration, band,
    steady_fraction."""
    scen_name = study.get("scenario", "nominal")
    if not isinstance(scen_name, str):
        raise SpecError(f"study.scenario: expected a string, got {scen_name!r}")
    with _as_spec_error("study.scenario"):
        sc = scenarios.get(scen_name)
    plant_name = study.get("plant", "analytic")
    if plant_name not in ("analytic", "mujoco"):
        raise SpecError(f"study.plant: expected 'analytic' or 'mujoco', got {plant_name!r}")
    sensor = study.get("sensor", "pose")
    if sensor not in ("pose", "encoders"):
        raise SpecError(f"study.sensor: expected 'pose' or 'encoders', got {sensor!r}")
    duration = _num(study.get("duration", sc.duration), "study.duration", positive=True)
    n_ctrl = round(duration / sc.control_dt)
    if n_ctrl < 2 or abs(n_ctrl * sc.control_dt - duration) > 1e-9 * max(1.0, duration):
        raise SpecError(
            f"study.duration: {duration!r} s must be a multiple of the control "
            f"period {sc.control_dt!r} s (and at least 2 of them)"
        )
    band = _triple(study.get("band", list(sc.reach_band)), "study.band")
    if min(band) <= 0.0:
        raise SpecError(f"study.band: must be > 0 on every axis, got {list(band)}")
    steady = _num(study.get("steady_fraction", 0.5), "study.steady_fraction", positive=True)
    if steady > 1.0:
        raise SpecError(f"study.steady_fraction: must be in (0, 1], got {steady!r}")
    return {
        "scenario": sc,
        "plant_name": plant_name,
        "sensor": sensor,
        "duration": duration,
        "band": band,
        "steady_fraction": steady,
    }


def _parse_plant(table: Any, sc: Scenario) -> dict[str, Any]:
    """``[plant]``: the PointSpec field plant (a Dist per parameter and for ``"I"``)."""
    plant_tab = _check_keys(table, _GRID_KEYS["plant"], "plant")
    plant = {}
    unit = Dist("fixed", relative=True)
    plant[INERTIA_KEY] = _dist_or(plant_tab, INERTIA_KEY, "plant", unit, relative_only=True)
    _check_positive(plant[INERTIA_KEY], 1.0, f"plant.{INERTIA_KEY}", "the inertia factor", "")
    for name in PARAM_NAMES:
        d = _dist_or(plant_tab, name, "plant", unit)
        _check_positive(d, getattr(sc.plant_params, name), f"plant.{name}", name, PARAM_UNITS[name])
        plant[name] = d
    return {"plant": plant}


def _parse_mismatch(table: Any) -> dict[str, Any]:
    """``[mismatch]``: the PointSpec fields mismatch and mismatch_scale."""
    mis_tab = _check_keys(table, _GRID_KEYS["mismatch"], "mismatch")
    scale = _num(mis_tab.get("scale", 1.0), "mismatch.scale", nonneg=True)
    mismatch = {}
    for name in (*PARAM_NAMES, INERTIA_KEY):
        d = _dist_or(mis_tab, name, "mismatch", Dist("fixed", relative=True), relative_only=True)
        # smallest controller/plant factor (a normal: its mean, below which half the draws lie)
        lowest = 1.0 + scale * (d.bias + (0.0 if d.kind == "normal" else d.a))
        if lowest <= 0.0:
            what = "impossible geometry" if name in ("R", "r") else "non-physical model"
            raise SpecError(
                f"mismatch.{name}: {what}: the controller's {name} can reach "
                f"{lowest:g} x the plant's (<= 0)"
            )
        mismatch[name] = d
    return {"mismatch": mismatch, "mismatch_scale": scale}


def _parse_disturbance(table: Any, sc: Scenario) -> dict[str, Any]:
    """``[disturbance]``: the PointSpec fields disturbance_kind, channel, amplitude, frequency,
    onset."""
    dist_tab = _check_keys(table, _GRID_KEYS["disturbance"] | {"channel"}, "disturbance")
    kind = dist_tab.get("kind", sc.disturbance.kind)
    if kind not in ("none", "step", "sine"):
        raise SpecError(f"disturbance.kind: expected 'none', 'step' or 'sine', got {kind!r}")
    channel = _triple(
        dist_tab.get("channel", list(sc.disturbance.channel)), "disturbance.channel", nonneg=False
    )
    dd = {}
    for name in ("amplitude", "frequency", "onset"):
        d = _dist_or(dist_tab, name, "disturbance", Dist("fixed", a=getattr(sc.disturbance, name)))
        if d.relative:
            raise SpecError(
                f"disturbance.{name}: give an absolute value or low/high, mean/std (no spread)"
            )
        lo, _ = d.bounds()
        if d.kind != "normal" and lo < 0.0:
            raise SpecError(f"disturbance.{name}: must be >= 0, the distribution allows {lo:g}")
        dd[name] = d
    if kind == "sine" and dd["frequency"].kind == "fixed" and dd["frequency"].a <= 0.0:
        raise SpecError("disturbance.frequency: a sine disturbance needs a frequency > 0 Hz")
    return {"disturbance_kind": kind, "channel": channel, **dd}


def _parse_initial_offset(table: Any, sc: Scenario) -> tuple[Dist, Dist, Dist]:
    """``[initial_offset]``: the (phi, theta, Zc) Dists (rad, rad, m)."""
    off_tab = _check_keys(table, _GRID_KEYS["initial_offset"], "initial_offset")
    offsets = []
    for k, ax in enumerate(X_NAMES):
        d = _dist_or(off_tab, ax, "initial_offset", Dist("fixed", a=sc.initial_offset[k]))
        if d.relative:
            raise SpecError(
                f"initial_offset.{ax}: give an absolute value (rad or m), "
                f"low/high or mean/std (no spread)"
            )
        offsets.append(d)
    return (offsets[0], offsets[1], offsets[2])


def _parse_noise(table: Any, sensor: str) -> dict:
    """``[noise]``: a (3,) standard deviation per key; none on the sensor not in use."""
    noise_tab = _check_keys(table, _NOISE_KEYS, "noise")
    noise = {k: _triple(noise_tab.get(k, 0.0), f"noise.{k}") for k in sorted(_NOISE_KEYS)}
    other = "encoder" if sensor == "pose" else "pose"
    for name in (f"{other}_std", f"{other}_rate_std"):
        if max(noise[name]) > 0.0:
            raise SpecError(
                f"noise.{name}: noise on the {other} sensor, but study.sensor = {sensor!r}"
            )
    return noise


def _parse_gains(table: Any, sc: Scenario) -> dict[str, Any]:
    """``[gains.fl]`` / ``[gains.smc]`` / ``[gains.<law>]``: the PointSpec fields fl_gains,
    smc_gains and law_gains."""
    gains_tab = _check_keys(table, {"fl", "smc", *_LAW_GAINS}, "gains")
    fl_tab = _check_keys(gains_tab.get("fl", {}), _FL_KEYS, "gains.fl")
    smc_tab = _check_keys(gains_tab.get("smc", {}), _SMC_KEYS, "gains.smc")
    return {
        "fl_gains": _fl_gains(fl_tab, sc),
        "smc_gains": _smc_gains(smc_tab, sc),
        "law_gains": _law_gains(gains_tab),
    }


def _fl_gains(fl_tab: dict, sc: Scenario) -> FLGains:
    """``[gains.fl]``: ``omega`` or ``kp``/``kd`` (default the scenario's)."""
    with _as_spec_error("gains.fl"):
        if "omega" in fl_tab:
            if {"kp", "kd"} & set(fl_tab):
                raise SpecError("gains.fl: give omega or kp/kd, not both")
            return FLGains.critically_damped(_gain(fl_tab["omega"], "gains.fl.omega"))
        return FLGains(
            kp=_gain(fl_tab.get("kp", list(sc.fl_gains.kp)), "gains.fl.kp"),
            kd=_gain(fl_tab.get("kd", list(sc.fl_gains.kd)), "gains.fl.kd"),
        )


def _smc_gains(smc_tab: dict, sc: Scenario) -> SMCGains:
    """``[gains.smc]``: each gain and the switching function (default the scenario's)."""
    sg = sc.smc_gains
    smc_kw: dict[str, Any] = {}
    for name in ("gamma", "eta", "beta", "eps", "boundary"):
        smc_kw[name] = _gain(smc_tab.get(name, list(getattr(sg, name))), f"gains.smc.{name}")
    sw = smc_tab.get("switching", sg.switching.value)
    try:
        smc_kw["switching"] = Switching(sw)
    except ValueError:
        raise SpecError(
            f"gains.smc.switching: expected one of "
            f"{', '.join(s.value for s in Switching)}, got {sw!r}"
        ) from None
    with _as_spec_error("gains.smc"):
        return SMCGains(**smc_kw)


def _check_fixed_plant(plant: dict, sc: Scenario) -> None:
    """A fixed plant must be a valid manipulator (drawn ones are checked per run)."""
    base = sc.plant_params
    fixed = {
        n: plant[n].bounds(getattr(base, n))[0] for n in PARAM_NAMES if plant[n].kind == "fixed"
    }
    with _as_spec_error("plant"):
        base.replace(**fixed)


def _law_gains(gains_tab: dict) -> dict:
    """The gains records of the controllers of :data:`_LAW_GAINS` from ``[gains.<name>]``."""
    out = {}
    for name, (cls, default, keys, zero_ok) in _LAW_GAINS.items():
        tab = _check_keys(gains_tab.get(name, {}), set(keys), f"gains.{name}")
        kw = {}
        for k in keys:
            key, value = f"gains.{name}.{k}", tab.get(k, list(getattr(default, k)))
            kw[k] = _triple(value, key, nonneg=True) if k in zero_ok else _gain(value, key)
        with _as_spec_error(f"gains.{name}"):
            out[name] = cls(**kw)
    return out


def _parse_implementation(raw: dict, sc: Scenario, duration: float, sensor: str) -> Implementation:
    """``[implementation]`` as an :class:`Implementation`, validated for the point's plant step
    and duration as ``rps3 simulate`` validates its options (messages name
    ``implementation.<key>``)."""
    tab = raw.get("implementation", {})
    if isinstance(tab, dict):
        for noise in ("pose_noise", "rate_noise", "seed"):
            if noise in tab:
                other = "the [noise] section" if noise != "seed" else "study.seed"
                raise SpecError(f"implementation.{noise}: given by {other} in a sweep spec")
    tab = _check_keys(tab, _IMPLEMENTATION_KEYS, "implementation")
    values: dict[str, Any] = {}
    for k, v in tab.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SpecError(f"implementation.{k}: expected a number, got {v!r}")
        values[k] = float(v)
    imp = dataclasses.replace(Implementation(), **values)
    try:
        imp.validate(
            sc.dt,
            duration,
            sensor=sensor,
            names={k: f"implementation.{k}" for k in _IMPLEMENTATION_KEYS},
        )
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    if imp.steps(sc.dt)[0] == 1:
        imp = dataclasses.replace(imp, control_period=None)
    return imp


def parse_spec(raw: dict, *, text: str = "") -> StudySpec:
    """Validate a spec dict (as :func:`tomllib.loads` returns it) into a :class:`StudySpec`.

    Raises:
        SpecError: the first problem, one line naming its key.
    """
    if not isinstance(raw, dict):
        raise SpecError(f"spec: expected a table, got {type(raw).__name__}")
    for k in raw:
        if k not in _SECTIONS:
            raise SpecError(
                f"{k}: unknown section (expected one of {', '.join(sorted(_SECTIONS))})"
            )
    raw = copy.deepcopy(raw)
    study = _check_keys(raw.get("study", {}), _STUDY_KEYS, "study")
    name = study.get("name", "study")
    if not isinstance(name, str) or not name:
        raise SpecError(f"study.name: expected a non-empty string, got {name!r}")
    ctrls = study.get("controllers", ["smc", "fl"])  # the paper's two unless named
    if isinstance(ctrls, str):
        ctrls = [ctrls]
    if (
        not isinstance(ctrls, list)
        or not ctrls
        or any(c not in CONTROLLER_NAMES for c in ctrls)
        or len(set(ctrls)) != len(ctrls)
    ):
        raise SpecError(
            f"study.controllers: expected distinct names among "
            f"{', '.join(CONTROLLER_NAMES)}, got {ctrls!r}"
        )
    samples = _int(study, "samples", 1, low=1)
    seed = _int(study, "seed", 0, low=0)
    chunk = _int(study, "chunk", DEFAULT_CHUNK, low=1)
    grid_tab = raw.get("grid", {})
    if not isinstance(grid_tab, dict):
        raise SpecError(f"grid: expected a table, got {grid_tab!r}")
    grid = []
    for key, values in _flatten_grid(grid_tab):
        if not _grid_key_ok(key):
            raise SpecError(f"grid.{key}: not a key that can be swept (see the spec format)")
        if not isinstance(values, list) or not values:
            raise SpecError(f"grid.{key}: expected a non-empty list of values, got {values!r}")
        grid.append((key, tuple(values)))
    n_points = math.prod(len(v) for _, v in grid)
    if n_points > MAX_GRID_POINTS:
        sizes = " x ".join(str(len(v)) for _, v in grid)
        raise SpecError(
            f"grid: {n_points:,} grid points ({sizes}); at most {MAX_GRID_POINTS:,} (draw the "
            f"parameter from a distribution instead, or split the study)"
        )
    points = []
    base = {k: v for k, v in raw.items() if k != "grid"}
    combos = list(itertools.product(*[v for _, v in grid])) if grid else [()]
    for index, combo in enumerate(combos):
        pr = copy.deepcopy(base)
        gv = {}
        for (key, _), value in zip(grid, combo, strict=True):
            _set_path(pr, key, value)
            gv[key] = value
        try:
            points.append(_parse_point(pr, index, gv))
        except SpecError as exc:
            if gv:
                raise SpecError(f"{exc} (at grid point {gv})") from None
            raise
    return StudySpec(
        name=name,
        controllers=tuple(ctrls),
        samples=samples,
        seed=seed,
        chunk=chunk,
        grid=tuple(grid),
        points=tuple(points),
        raw=raw,
        text=text,
        chunk_auto="chunk" not in study,
    )


def _int(study: dict, key: str, default: int, *, low: int) -> int:
    """``study[key]`` (default ``default``): an integer >= ``low``."""
    v = study.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise SpecError(f"study.{key}: expected an integer >= {low}, got {v!r}")
    return v


def _flatten_grid(tab: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """``{"gains": {"fl": {"omega": [..]}}}`` or ``{"gains.fl.omega": [..]}`` -> pairs."""
    out = []
    for k, v in tab.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten_grid(v, key + ".")
        else:
            out.append((key, v))
    return out


def load_spec(path: str | Path) -> StudySpec:
    """Read and validate a TOML spec file.

    Raises:
        SpecError: the file cannot be read, is not UTF-8, or holds invalid TOML or an
            invalid spec (one line, naming the file and the key).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SpecError(f"{p}: cannot read the spec: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(
            f"{p}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            f"save the spec as UTF-8 (TOML files are UTF-8)"
        ) from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{p}: invalid TOML: {exc}") from None
    try:
        return parse_spec(raw, text=text)
    except SpecError as exc:
        raise SpecError(f"{p}: {exc}") from None
