"""What a closed-loop implementation of :func:`rps3_mj.sim.batch.simulate_batch` is given and
what it writes: one :class:`LoopSpec` (the validated live runs) and one :class:`LoopOutput`.

``simulate_batch`` validates the arguments, screens feasibility, builds these two and hands
them to ONE loop implementation: the general loop in :mod:`rps3_mj.sim.batch` (any
controller object, any disturbance callable, both plants and sensors; the reference
behaviour) or a compiled loop for the common cases. Every implementation must write the same
samples, statuses, divergence times and messages (``tests/test_batch.py`` compares them).

Indices: the spec describes the L live runs ``j = 0..L-1``; ``spec.run[j]`` is run j's index
in the batch of B runs; the output arrays are batch-sized (B rows).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control.references import ReferenceSample
from rps3_mj.model.params import Params

__all__ = ["RECORDED", "LoopOutput", "LoopSpec"]

#: The 3-wide recorded fields in the order the compiled loops keep them (their record tuple);
#: ``loop_violation`` (1 wide) is passed apart (NaN on the analytic plant).
RECORDED = (
    "x",
    "xd",
    "x_ref",
    "xd_ref",
    "e",
    "e_dot",
    "F",
    "disturbance",
    "s",
    "xdd_star",
    "S_dot_star",
    "l",
)


@dataclass(frozen=True, eq=False)
class LoopSpec:
    """The live runs of a batch, validated (SI units; x = (phi, theta, Zc) in rad, rad, m).

    Attributes:
        plant, sensor: ``"analytic"`` / ``"mujoco"``, ``"pose"`` / ``"encoders"`` (the enums of
            :mod:`rps3_mj.sim.plants`).
        n_ctrl, n_sub: control periods, integration steps per period (N = n_ctrl + 1 samples).
        dt, control_dt: integration step and control period (s).
        run: (L,) batch index of each live run.
        controllers: L controllers (FL / SMC or any object with ``compute``).
        params: L plant parameter sets; models: L MuJoCo models or None (MuJoCo only).
        x0, xd0: (L, 3) initial states and rates.
        force_limit: (L,) actuator limits (N), ``inf`` for none.
        noise: (L, N, 2, 3) additive sensor noise or None.
        ref_tab: distinct references sampled on the time grid; ``ref_of`` (L,) run j's entry.
        disturbances: L disturbances (``Disturbance`` or a callable ``d(t)``, N).
        dist_zero: every run has no disturbance.
        dist_tab: (n_distinct, N, n_sub, 3) disturbance table at ``t_k + i dt`` or None
            (evaluate per step); ``dist_of`` (L,) run j's row.
        threads: MuJoCo worker threads (None: min(L, CPU count)).
        progress: optional ``progress(t, duration)`` callback (s), ~100 calls.
        n_delay: measurement-to-actuation delay (plant steps).
        force_rate_limit: (L,) force-rate limits (N/s, inf: none) or None.
        encoder_resolution: (L,) leg-encoder resolutions (m, 0: none) or None.
        actuator_tau: the time constant (s) of a first-order lag of every leg actuator, or
            None (ideal actuators).
    """

    plant: Any
    sensor: Any
    n_ctrl: int
    n_sub: int
    dt: float
    control_dt: float
    run: NDArray[np.int64]
    controllers: Sequence[Any]
    params: Sequence[Params]
    models: Sequence[Any]
    x0: NDArray[np.float64]
    xd0: NDArray[np.float64]
    force_limit: NDArray[np.float64]
    noise: NDArray[np.float64] | None
    ref_tab: Sequence[ReferenceSample]
    ref_of: NDArray[np.int64]
    disturbances: Sequence[Any]
    dist_zero: bool
    dist_tab: NDArray[np.float64] | None
    dist_of: NDArray[np.int64]
    threads: int | None
    progress: Callable[[float, float], None] | None
    n_delay: int = 0
    force_rate_limit: NDArray[np.float64] | None = None
    encoder_resolution: NDArray[np.float64] | None = None
    actuator_tau: float | None = None

    @property
    def size(self) -> int:
        """L, the number of live runs."""
        return int(self.run.size)

    @property
    def duration(self) -> float:
        """Simulated time (s)."""
        return self.n_ctrl * self.control_dt


@dataclass(eq=False)
class LoopOutput:
    """What a loop writes (batch-sized arrays; rows of runs that are not live stay as given).

    Attributes:
        rec: ``{field: (B, N[, 3])}`` recorded samples, NaN where not written.
        samples: (B,) samples written per run.
        divergence_time: (B,) time of the last sample of a run that diverged (s), else NaN.
        saturated: (B,) samples at which the force limit clipped.
        active: (L,) False for a live run that diverged; ``messages`` {j: why}.
        integrator: the integrator's name for the metadata (e.g. ``"RK4"``).
    """

    rec: Mapping[str, NDArray[np.float64]]
    samples: NDArray[np.int64]
    divergence_time: NDArray[np.float64]
    saturated: NDArray[np.int64]
    active: NDArray[np.bool_]
    messages: dict[int, str] = field(default_factory=dict)
    integrator: str = ""

    def fail(self, spec: LoopSpec, j: int, t: float, message: str) -> bool:
        """Mark live run j diverged at time t (s) (its last sample); False if it was already."""
        if not self.active[j]:
            return False
        self.active[j] = False
        self.messages[j] = message
        self.divergence_time[spec.run[j]] = t
        return True
