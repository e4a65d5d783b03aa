"""The paper's simulation scenarios (section 4), every value the paper leaves open chosen here.

The paper gives the parameters (Table 1), the disturbances (a 100 N step, a 1 Hz 100 N sine)
and the uncertain parameter set, but not the reference, the initial off-track, the gains,
the time step or the disturbance channel. They are chosen ONCE, in this module:

=====================  =====================================================================
reference              phi_r = 0.10 sin(pi t) rad, theta_r = 0.10 cos(pi t) rad,
                       Zc_r = 0.50 + 0.05 sin(pi t) m (0.5 Hz; the platform normal circles
                       at 5.7 deg tilt while heaving +-5 cm around the home height 0.5 m)
initial off-track      x(0) = x_r(0) + (+0.10 rad, -0.10 rad, -0.05 m), x_dot(0) = 0
                       ("large": as big as the reference amplitude on every axis)
duration               10 s
integration step       dt = 1 ms (RK4 on the analytic plant; MuJoCo's RK4 at 1 ms)
control rate           1 kHz, zero-order hold (control_dt = 1 ms)
disturbance channel    added to all three leg forces equally (eq. 37, F_applied = F + d):
                       mostly a vertical push, hence felt mainly by Zc
step disturbance       d_i(t) = 100 N for t >= 2 s (after the initial transient)
sine disturbance       d_i(t) = 100 N sin(2 pi 1 Hz (t - 2 s)) for t >= 2 s
actuator limit         ``|F_i|`` <= 3000 N (never reached in these scenarios; applied by the plant)
FL gains               Kp = 225 1/s^2, Kd = 30 1/s on every axis: double pole at -15 1/s
SMC gains              gamma = 15 1/s (same slope as FL's poles, so the comparison is about
                       the reaching law), eta = 2 1/s, beta = 30 1/s^2 (>= eta gamma),
                       eps = (8, 8, 10) (rad/s^2, rad/s^2, m/s^2),
                       saturation with boundary layer Phi = 0.02 (rad/s, rad/s, m/s):
                       inside it the s-loop gain eps/Phi = 400-500 1/s, i.e. 0.4-0.5 per
                       1 kHz control period (the sampled loop is stable below 2)
reaching band          ``|e|`` <= (2 mrad, 2 mrad, 1 mm) for the reaching time
=====================  =====================================================================

With these values FL's steady-state Zc error under the step is about f_Z / Kp (f_Z, the task
acceleration the 100 N disturbance causes, is ~6 m/s^2: ~2.7 cm), while SMC's is bounded by
``f_Z Phi_Z / (gamma_Z eps_Z)`` (~0.8 mm); SMC's eps exceeds the matched perturbation bound
computed by :func:`rps3_mj.control.controllers.matched_perturbation_bound` over the reference (the
margin is reported by :meth:`Scenario.controller`).

Scenarios: ``nominal`` (exact model, no disturbance), ``step``, ``sine``, ``uncertain``
(controller model = Table 1's uncertain column, plant = nominal), and the combinations
``uncertain+step`` and ``uncertain+sine`` (any order of the parts).
"""

from __future__ import annotations

import math

from rps3_mj.control.controllers import FLGains, SMCGains, Switching
from rps3_mj.control.references import SinusoidalReference
from rps3_mj.model.params import Params
from rps3_mj.sim.scenario import Disturbance, DisturbanceKind, Scenario

__all__ = ["SCENARIO_NAMES", "get", "names"]

# --------------------------------------------------------------------------------------------
# the chosen values (see the module docstring)
# --------------------------------------------------------------------------------------------
REFERENCE = SinusoidalReference(
    mean=(0.0, 0.0, 0.5),
    amplitude=(0.10, 0.10, 0.05),
    frequency=(0.5, 0.5, 0.5),
    phase=(0.0, math.pi / 2, 0.0),
)
INITIAL_OFFSET = (0.10, -0.10, -0.05)
DURATION = 10.0
DT = 1e-3
CONTROL_DT = 1e-3
FORCE_LIMIT = 3000.0
DISTURBANCE_ONSET = 2.0
DISTURBANCE_AMPLITUDE = 100.0
SINE_FREQUENCY = 1.0
REACH_BAND = (2e-3, 2e-3, 1e-3)
FL_GAINS = FLGains.critically_damped(15.0)
SMC_GAINS = SMCGains(
    gamma=15.0,
    eta=2.0,
    beta=30.0,
    eps=(8.0, 8.0, 10.0),
    boundary=(0.02, 0.02, 0.02),
    switching=Switching.SATURATION,
)

_DISTURBANCES = {
    "step": (
        "100 N step on every leg from t = 2 s",
        Disturbance(DisturbanceKind.STEP, DISTURBANCE_AMPLITUDE, 0.0, DISTURBANCE_ONSET),
    ),
    "sine": (
        "1 Hz, 100 N sinusoid on every leg from t = 2 s",
        Disturbance(DisturbanceKind.SINE, DISTURBANCE_AMPLITUDE, SINE_FREQUENCY, DISTURBANCE_ONSET),
    ),
}

#: The named scenarios (combinations join parts with '+', in any order).
SCENARIO_NAMES = ("nominal", "step", "sine", "uncertain", "uncertain+step", "uncertain+sine")


def names() -> tuple[str, ...]:
    """The scenario names accepted by :func:`get`."""
    return SCENARIO_NAMES


def get(name: str) -> Scenario:
    """The scenario called ``name`` (see the module docstring).

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if not isinstance(name, str):
        raise ValueError(f"scenario name must be a string, got {name!r}")
    parts = [p.strip() for p in name.strip().lower().split("+") if p.strip()]
    known = {"nominal", "uncertain", *(_DISTURBANCES)}
    if (
        not parts
        or any(p not in known for p in parts)
        or len(set(parts)) != len(parts)
        or ("nominal" in parts and len(parts) > 1)
        or sum(p in _DISTURBANCES for p in parts) > 1
    ):
        raise ValueError(
            f"unknown scenario {name!r}; expected one of "
            f"{', '.join(SCENARIO_NAMES)} (parts may be joined with '+' in any "
            f"order)"
        )
    plant = Params()
    uncertain = "uncertain" in parts
    dist_part = next((p for p in parts if p in _DISTURBANCES), None)
    desc = ["sinusoidal tracking from a large initial off-track"]
    disturbance = Disturbance()
    if dist_part is not None:
        d_desc, disturbance = _DISTURBANCES[dist_part]
        desc.append(d_desc)
    if uncertain:
        desc.append("controller model from Table 1's uncertain column, plant nominal")
    else:
        desc.append("exact model")
    canonical = (
        "+".join((["uncertain"] if uncertain else []) + ([dist_part] if dist_part else []))
        or "nominal"
    )
    return Scenario(
        name=canonical,
        description="; ".join(desc),
        reference=REFERENCE,
        initial_offset=INITIAL_OFFSET,
        disturbance=disturbance,
        plant_params=plant,
        controller_params=Params.paper_uncertain() if uncertain else plant,
        fl_gains=FL_GAINS,
        smc_gains=SMC_GAINS,
        duration=DURATION,
        dt=DT,
        control_dt=CONTROL_DT,
        force_limit=FORCE_LIMIT,
        reach_band=REACH_BAND,
        tags=tuple(parts),
    )
