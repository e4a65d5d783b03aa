"""The analytic 3-RPS model against the MuJoCo model: the checks and sweeps behind
``docs/model_vs_mujoco/report.md``.

Each function compares one family of quantities at given states and returns the errors (no
printing, no files; ``validate/model_vs_mujoco.py`` writes the report, and
``tests/test_model_vs_mujoco.py`` runs the same functions in a fast form):

* :func:`kinematics_check`: MuJoCo's sites vs the analytic ball positions B_i, loop gaps, leg
  lengths, forward kinematics vs MuJoCo's pose (m);
* :func:`jacobian_check`: the natural orthogonal complement N vs MuJoCo's, and W N_mj = I;
* :func:`dynamics_check`: forward and inverse dynamics (relative errors per state);
* :func:`weighting_sweep`: ``mj_forward`` accuracy vs the loop stiffening ``invweight_scale``;
* :func:`open_loop_comparison`: ``mj_step`` trajectories per integrator and step vs the
  massless-leg model integrated with DOP853 (:func:`analytic_rollout`);
* :func:`leg_mass_sweep`: how far the massless-leg assumption holds as the legs get heavier;
* :func:`warning_free_rollout`: 1 s under bounded random forces without a MuJoCo warning.

Units: SI and radians; poses ``q = [Xc, Yc, Zc, phi, theta, psi]`` in the base frame, leg
rates S (m/s), leg forces F (N). Relative errors are 2-norms over the three legs.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from rps3_mj.mj import builder
from rps3_mj.mj.analysis import (
    inverse_leg_forces,
    natural_complement,
    rigid_slide_accelerations,
    slide_accelerations,
)
from rps3_mj.mj.state import (
    apply_leg_forces,
    leg_state,
    loop_violation,
    platform_pose,
    set_state,
    site_positions,
)
from rps3_mj.model import dynamics as dyn
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params

__all__ = [
    "ASYM",
    "HOLD",
    "LEG_MASSES",
    "LEG_MASS_HEADER",
    "OPEN_LOOP_CONFIGS",
    "SEED",
    "WEIGHTING_SCALES",
    "State",
    "analytic_rollout",
    "dynamics_check",
    "force_history",
    "jacobian_check",
    "kinematics_check",
    "leg_mass_sweep",
    "leg_mass_thresholds",
    "model_settings",
    "mujoco_rollout",
    "open_loop_comparison",
    "open_loop_start",
    "random_states",
    "relative_error",
    "warning_free_rollout",
    "weighting_sweep",
]

#: Ixx != Iyy so that errors in the (Ixx - Iyy) terms show (conventions).
ASYM = Params(Ixx=4.0, Iyy=6.0, Izz=9.0)
#: Force-history hold interval (s): forces are piecewise constant on this grid in both models.
HOLD = 0.01
#: Seed of the report's random states.
SEED = 20170621

#: One state: pose q (6,), leg rates S (3,) (m/s), leg forces F (3,) (N).
State = tuple[np.ndarray, np.ndarray, np.ndarray]


def random_states(
    rng: np.random.Generator, n: int, params: Params, s_max: float = 1.0, f_max: float = 400.0
) -> list[State]:
    """n random (q, S, F): ``|phi|``,``|theta|`` <= 0.3 rad, Zc in [0.35, 0.7] m, ``|S_i|`` <= s_max m/s,
    F_i in [0, f_max] N (the platform weighs 490 N)."""
    x = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.35, 0.7, n)]
    )
    q = kin.full_pose(x, params)
    return [(q[k], rng.uniform(-s_max, s_max, 3), rng.uniform(0.0, f_max, 3)) for k in range(n)]


def relative_error(a: ArrayLike, b: ArrayLike) -> float:
    """``|a - b| / |b|`` (2-norms)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def kinematics_check(
    model: mujoco.MjModel, states: Sequence[State], params: Params
) -> dict[str, float]:
    """Site positions vs B_i, loop gaps, leg lengths, FK vs the assembled pose (max errors, m)."""
    data = mujoco.MjData(model)
    out = {"site_vs_B": 0.0, "loop_gap": 0.0, "leg_length": 0.0, "fk_vs_pose": 0.0}
    for q, S, _ in states:
        set_state(model, data, q, S)
        sites = site_positions(model, data)
        B = kin.ball_positions(q, params)
        out["site_vs_B"] = max(
            out["site_vs_B"],
            float(np.abs(sites["tip"] - B).max()),
            float(np.abs(sites["ball"] - B).max()),
        )
        out["loop_gap"] = max(out["loop_gap"], float(loop_violation(model, data).max()))
        l, _ = leg_state(model, data)
        out["leg_length"] = max(
            out["leg_length"], float(np.abs(l - kin.leg_lengths(q, params)).max())
        )
        q_mj, _ = platform_pose(model, data)
        q_fk = kin.forward_kinematics(l, params, guess=kin.home_pose(params))
        out["fk_vs_pose"] = max(out["fk_vs_pose"], float(np.abs(q_fk - q_mj).max()))
    return out


def jacobian_check(
    model: mujoco.MjModel, states: Sequence[State], params: Params
) -> dict[str, float]:
    """Analytic N vs MuJoCo's (mj_jacSite/mj_jacBody null space), and W N_mj = I (max abs)."""
    data = mujoco.MjData(model)
    out = {"N": 0.0, "W_N_mj": 0.0}
    for q, _, _ in states:
        set_state(model, data, q, np.zeros(3))
        N_mj = natural_complement(model, data)
        out["N"] = max(out["N"], float(np.abs(N_mj - kin.natural_complement(q, params)).max()))
        out["W_N_mj"] = max(
            out["W_N_mj"], float(np.abs(kin.leg_jacobian(q, params) @ N_mj - np.eye(3)).max())
        )
    return out


def dynamics_check(
    model: mujoco.MjModel, states: Sequence[State], params: Params
) -> dict[str, np.ndarray]:
    """Relative errors of leg accelerations and forces, one per state.

    ``forward``: mj_forward slide qacc vs forward_dynamics; ``rigid``: the exact rigid solve from
    MuJoCo's M, bias and loop Jacobians vs forward_dynamics; ``inverse``: mj_inverse forces vs
    inverse_dynamics at S_dot = forward_dynamics(F); ``gravity``: the same at S = S_dot = 0.
    """
    data = mujoco.MjData(model)
    rows: dict[str, list[float]] = {"forward": [], "rigid": [], "inverse": [], "gravity": []}
    zero = np.zeros(3)
    for q, S, F in states:
        a = dyn.forward_dynamics(q, S, F, params)
        rows["forward"].append(relative_error(slide_accelerations(model, data, q, S, F), a))
        rows["rigid"].append(relative_error(rigid_slide_accelerations(model, data, q, S, F), a))
        F_mj, _ = inverse_leg_forces(model, data, q, S, a)
        rows["inverse"].append(relative_error(F_mj, dyn.inverse_dynamics(q, S, a, params)))
        G_mj, _ = inverse_leg_forces(model, data, q, zero, zero)
        rows["gravity"].append(relative_error(G_mj, dyn.inverse_dynamics(q, zero, zero, params)))
    return {k: np.array(v) for k, v in rows.items()}


def force_history(t: float, F0: np.ndarray, amplitude: float) -> np.ndarray:
    """Piecewise-constant (on the HOLD grid) quasi-random leg forces around F0 (N)."""
    tk = np.floor(t / HOLD + 1e-9) * HOLD
    return F0 + amplitude * np.array(
        [np.sin(2 * np.pi * 1.3 * tk), np.cos(3.1 * tk), np.sin(5.0 * tk + 1.0)]
    )


def analytic_rollout(
    q0: np.ndarray, S0: np.ndarray, F0: np.ndarray, amplitude: float, T: float, params: Params
) -> tuple[np.ndarray, np.ndarray]:
    """Reference: the massless-leg model integrated with DOP853 (rtol 1e-12) interval by
    interval of the force grid. Returns times (n,) (s) and poses (n, 6) on the HOLD grid."""
    xi = list(kin.X_INDEX)
    ts = np.arange(int(round(T / HOLD)) + 1) * HOLD
    y = np.concatenate([q0[xi], S0])
    poses = [q0]
    for a, b in itertools.pairwise(ts):
        F = force_history(a, F0, amplitude)

        def rhs(_t: float, y: np.ndarray, F: np.ndarray = F) -> np.ndarray:
            q = kin.full_pose(y[:3], params)
            xd = (kin.natural_complement(q, params) @ y[3:])[xi]
            return np.concatenate([xd, dyn.forward_dynamics(q, y[3:], F, params)])

        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        poses.append(kin.full_pose(y[:3], params))
    return ts, np.array(poses)


def mujoco_rollout(
    model: mujoco.MjModel,
    q0: np.ndarray,
    S0: np.ndarray,
    F0: np.ndarray,
    amplitude: float,
    T: float,
    params: Params | None = None,
) -> dict[str, Any]:
    """mj_step from (q0, S0) under the same force history; pose and loop gap on the HOLD grid.

    Returns times ``t`` (n,) (s), poses ``q`` (n, 6), loop gaps ``gap`` (n,) (m) and
    ``warnings``, the summed data.warning counters."""
    data = mujoco.MjData(model)
    set_state(model, data, q0, S0, params=params)
    dt = model.opt.timestep
    n = int(round(T / dt))
    every = int(round(HOLD / dt))
    poses, gaps = [], []
    for k in range(n + 1):
        if k % every == 0:
            poses.append(platform_pose(model, data)[0])
            gaps.append(float(loop_violation(model, data).max()))
        if k < n:
            apply_leg_forces(model, data, force_history(k * dt, F0, amplitude))
            mujoco.mj_step(model, data)
    return {
        "t": np.arange(len(poses)) * HOLD,
        "q": np.array(poses),
        "gap": np.array(gaps),
        "warnings": int(data.warning.number.sum()),
    }


def open_loop_start(params: Params) -> State:
    """Initial state off the home pose with leg rates, and the static forces F0 there (N)."""
    q0 = kin.full_pose([0.05, -0.03, 0.5], params)
    S0 = np.array([0.05, -0.02, 0.03])
    F0 = dyn.inverse_dynamics(q0, np.zeros(3), np.zeros(3), params)
    return q0, S0, F0


def warning_free_rollout(
    model: mujoco.MjModel, T: float = 1.0, amplitude: float = 50.0, seed: int = 0
) -> dict[str, Any]:
    """1 s from the home keyframe under bounded quasi-random forces (home ctrl + uniform noise
    held 10 ms, ``|noise|`` <= amplitude N), as MuJoCo Menagerie's model test; the counters of every
    data.warning entry, finiteness and the largest loop gap (m)."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    key = model.key("home").id
    mujoco.mj_resetDataKeyframe(model, data, key)
    ctrl0 = model.key_ctrl[key].copy()
    n = int(round(T / model.opt.timestep))
    every = int(round(HOLD / model.opt.timestep))
    gap = 0.0
    for k in range(n):
        if k % every == 0:
            data.ctrl[:] = ctrl0 + rng.uniform(-amplitude, amplitude, model.nu)
            gap = max(gap, float(loop_violation(model, data).max()))
        mujoco.mj_step(model, data)
    return {
        "warnings": {mujoco.mjtWarning(i).name: int(c) for i, c in enumerate(data.warning.number)},
        "finite": bool(np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))),
        "max_loop_gap": gap,
        "final_Zc": float(platform_pose(model, data)[0][2]),
    }


def model_settings() -> dict[str, Any]:
    """The builder defaults the comparison runs with (JSON-ready)."""
    return {
        "leg_mass": builder.LEG_MASS,
        "invweight_scale": builder.INVWEIGHT_SCALE,
        "timestep": builder.TIMESTEP,
        "integrator": "RK4",
        "solver": "Newton",
        "tolerance": 0.0,
        "iterations": builder.SOLVER_ITERATIONS,
        "solref": list(builder.EQ_SOLREF),
        "solimp": list(builder.EQ_SOLIMP),
    }


def _max_forward_error(
    model: mujoco.MjModel, states: Sequence[State], params: Params
) -> list[float]:
    data = mujoco.MjData(model)
    return [
        relative_error(
            slide_accelerations(model, data, q, S, F), dyn.forward_dynamics(q, S, F, params)
        )
        for q, S, F in states
    ]


#: ``body_invweight0`` scales swept (x the platform's); None = MuJoCo's default weighting.
WEIGHTING_SCALES: tuple[float | None, ...] = (None, 1e-2, 1e-4, 1e-6, 1e-8)


def weighting_sweep(
    states: Sequence[State], params: Params, scales: Sequence[float | None] = WEIGHTING_SCALES
) -> list[list[Any]]:
    """``[scale or "default", max relative error of mj_forward's leg accelerations]`` per
    loop-stiffening scale."""
    rows = []
    for sc in scales:
        m = builder.build(params, visual=False, invweight_scale=sc)
        rows.append(
            ["default" if sc is None else sc, float(np.max(_max_forward_error(m, states, params)))]
        )
    return rows


#: (integrator, timestep (s)) of the open-loop comparison.
OPEN_LOOP_CONFIGS: tuple[tuple[str, float], ...] = (
    ("RK4", 2e-3),
    ("RK4", 1e-3),
    ("RK4", 5e-4),
    ("Euler", 1e-3),
    ("Euler", 2.5e-4),
    ("implicitfast", 1e-3),
    ("implicit", 1e-3),
)


def open_loop_comparison(
    start: State,
    q_ref: np.ndarray,
    amplitude: float,
    T: float,
    params: Params,
    configs: Sequence[tuple[str, float]] = OPEN_LOOP_CONFIGS,
) -> dict[str, dict[str, Any]]:
    """Per ``"<integrator> dt=<dt>"``: the pose error against ``q_ref`` (n,) (max over the
    pose, m and rad), the loop gaps (n,) (m) and the warning count of an :func:`mujoco_rollout`
    (connect solref = 2 dt)."""
    q0, S0, F0 = start
    out = {}
    for integ, dt in configs:
        m = builder.build(params, visual=False, integrator=integ, timestep=dt, solref=(2 * dt, 1.0))
        r = mujoco_rollout(m, q0, S0, F0, amplitude, T)
        out[f"{integ} dt={dt:g}"] = {
            "pose_err": np.abs(r["q"] - q_ref).max(axis=1),
            "gap": r["gap"],
            "warnings": r["warnings"],
        }
    return out


#: Leg masses swept (kg per leg).
LEG_MASSES: tuple[float, ...] = (1e-6, 1e-4, 1e-2, 1e-1, 0.3, 1.0, 5.0)
#: Columns of a :func:`leg_mass_sweep` row (``gc``: leg gravity compensated).
LEG_MASS_HEADER = ("leg_mass", "acc_max_gc", "acc_med_gc", "traj_gc", "acc_max", "acc_med", "traj")


def leg_mass_sweep(
    states: Sequence[State],
    start: State,
    q_ref: np.ndarray,
    amplitude: float,
    T: float,
    params: Params,
    masses: Sequence[float] = LEG_MASSES,
) -> list[list[float]]:
    """One row per leg mass (columns :data:`LEG_MASS_HEADER`): max and median relative error
    of the leg accelerations over ``states`` and the largest open-loop pose error against
    ``q_ref``, with leg gravity compensated, then with physical legs."""
    q0, S0, F0 = start
    rows = []
    for lm in masses:
        row = [lm]
        for gc in (True, False):
            m = builder.build(params, visual=False, leg_mass=lm, leg_gravcomp=gc)
            errs = _max_forward_error(m, states, params)
            r = mujoco_rollout(m, q0, S0, F0, amplitude, T)
            row += [
                float(np.max(errs)),
                float(np.median(errs)),
                float(np.abs(r["q"] - q_ref).max()),
            ]
        rows.append(row)
    return rows


def _crossing(sweep: np.ndarray, col: int, level: float) -> float | None:
    """Leg mass where column ``col`` crosses ``level``, log-log interpolated between swept
    masses (None: never, or already at the lightest)."""
    over = np.nonzero(sweep[:, col] > level)[0]
    if not over.size or over[0] == 0:
        return None
    k = over[0]
    lx, ly = np.log(sweep[k - 1 : k + 1, 0]), np.log(sweep[k - 1 : k + 1, col])
    return float(np.exp(lx[0] + (np.log(level) - ly[0]) * (lx[1] - lx[0]) / (ly[1] - ly[0])))


def leg_mass_thresholds(
    rows: Sequence[Sequence[float]], level: float = 0.01
) -> dict[str, float | None]:
    """Leg masses (kg) where the acceleration error first exceeds ``level`` (1 %)."""
    sw = np.array(rows)
    return {
        "first_mass_over_1pct_acc_median": _crossing(sw, 5, level),
        "first_mass_over_1pct_acc_median_gravcomp": _crossing(sw, 2, level),
        "first_mass_over_1pct_acc_max": _crossing(sw, 4, level),
        "first_mass_over_1pct_acc_max_gravcomp": _crossing(sw, 1, level),
    }
