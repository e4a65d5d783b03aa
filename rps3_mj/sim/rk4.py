"""The analytic plant's control period, written once: ``n_sub`` RK4 steps of the reduced model
``Mx(x) x'' + bx(x, x') = J_x^T (F + d)`` in x = (phi, theta, Zc) (rad, rad, m), then the
plant's terms at the new state and the state check of every plant.

The compiled analytic loop (:mod:`rps3_mj.sim.analytic_rollout`) calls :func:`period` inside
its kernel; :class:`rps3_mj.sim.plants.AnalyticPlant` (the general loop's analytic plant)
calls the same function through :func:`advance` (compiled over the active runs on the
numba backend, plain Python on the numpy path). There is no second RK4.

Per run the state is one :data:`STATE` record: x, x' and the terms at x (leg lengths l (m),
rates S (m/s), J_x (row-major), Mx, bx), det J_x at x0, and the actuators: their forces
``act`` (N) and time constant ``tau`` (s; 0: ideal actuators, the applied force is the
command). With ``tau > 0`` each leg's force obeys ``act' = (u - act) / tau`` for the command
u, integrated by the same RK4 stages as the platform (as MuJoCo's RK4 integrates a
``dyntype="filter"`` actuator's activation), and the plant is driven by ``act``. The first RK4 stage of each step
after the first uses the physics core's forward dynamics
(:func:`rps3_mj.model.core.fill_kernel`); the first stage of a period reuses the terms of
its start state and solves ``Mx x'' = J_x^T u - bx`` by a 3x3 elimination with partial
pivoting (an exact zero pivot fails the run: ``Status.MODEL_FAILED``). After every RK4 step
the state must be finite and inside the workspace (the forward model's domain,
:func:`rps3_mj.sim.status.task_status`); after the period the full
:func:`rps3_mj.sim.status.state_status` (loop gap 0: the loops are closed by construction).

Importing this module does not import numba.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rps3_mj.model import core
from rps3_mj.sim import status

__all__ = ["STATE", "advance", "period", "register_jitables", "scratch", "terms"]

#: One run of the analytic plant (SI units; x = (phi, theta, Zc)).
STATE = np.dtype(
    [
        ("x", "f8", 3),
        ("xd", "f8", 3),
        ("l", "f8", 3),
        ("S", "f8", 3),
        ("J", "f8", 9),
        ("Mx", "f8", 9),
        ("bx", "f8", 3),
        ("det0", "f8"),
        ("act", "f8", 3),
        ("tau", "f8"),
    ]
)

_RUNNING = int(status.Status.RUNNING)
_MODEL_FAILED = int(status.Status.MODEL_FAILED)


def scratch() -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Work arrays of :func:`period` / :func:`terms` for one thread: the core's (ROWS, 1)
    output column and (1, 3) position, velocity and force rows."""
    return np.empty((core.ROWS, 1)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))


def _solve3(M, b):
    """x = M^-1 b for a 3x3 M (tuple rows) by Gaussian elimination with partial pivoting
    (LAPACK's getrf/getrs order: first largest pivot, multipliers by the reciprocal pivot).
    Returns (x, ok); ok is False for an exact zero pivot."""
    r0 = (M[0][0], M[0][1], M[0][2], b[0])
    r1 = (M[1][0], M[1][1], M[1][2], b[1])
    r2 = (M[2][0], M[2][1], M[2][2], b[2])
    if abs(r1[0]) > abs(r0[0]) and abs(r1[0]) >= abs(r2[0]):
        r0, r1 = r1, r0
    elif abs(r2[0]) > abs(r0[0]) and abs(r2[0]) > abs(r1[0]):
        r0, r2 = r2, r0
    ok = r0[0] != 0.0
    rp = 1.0 / r0[0]
    f = r1[0] * rp
    r1 = (0.0, r1[1] - f * r0[1], r1[2] - f * r0[2], r1[3] - f * r0[3])
    f = r2[0] * rp
    r2 = (0.0, r2[1] - f * r0[1], r2[2] - f * r0[2], r2[3] - f * r0[3])
    if abs(r2[1]) > abs(r1[1]):
        r1, r2 = r2, r1
    ok = ok and r1[1] != 0.0
    f = r2[1] * (1.0 / r1[1])
    r2 = (0.0, 0.0, r2[2] - f * r1[2], r2[3] - f * r1[3])
    ok = ok and r2[2] != 0.0
    x2 = r2[3] / r2[2]
    x1 = (r1[3] - r1[2] * x2) / r1[1]
    x0 = (r0[3] - r0[1] * x1 - r0[2] * x2) / r0[0]
    return (x0, x1, x2), ok


def _forward(par, pi, flags, x, v, u, work):
    """x'' (tuple) at (x, x') under leg forces u (N): the core's forward dynamics."""
    buf, pos, vel, frc = work
    for c in range(3):
        pos[0, c] = x[c]
        vel[0, c] = v[c]
        frc[0, c] = u[c]
    core.fill_kernel(par, pi, pos, vel, frc, 0, core.MODE_TASK, flags | core.FORWARD, buf, 0)
    return (buf[core.O_XDD, 0], buf[core.O_XDD + 1, 0], buf[core.O_XDD + 2, 0])


def terms(par, pi, flags, st, work):
    """The plant's terms at the state of record ``st`` written into it; returns det J_x."""
    buf, pos, vel, frc = work
    x, xd = st["x"], st["xd"]
    for c in range(3):
        pos[0, c] = x[c]
        vel[0, c] = xd[c]
    core.fill_kernel(
        par, pi, pos, vel, frc, 0, core.MODE_TASK, flags | core.POSE | core.TASK, buf, 0
    )
    l, S, bx, J, Mx = st["l"], st["S"], st["bx"], st["J"], st["Mx"]
    for c in range(3):
        l[c] = buf[core.O_L + c, 0]
        S[c] = buf[core.O_S + c, 0]
        bx[c] = buf[core.O_BX + c, 0]
    for c in range(9):
        J[c] = buf[core.O_JX + c, 0]
        Mx[c] = buf[core.O_MX + c, 0]
    return buf[core.O_DET, 0]


def period(plant, st, F, D, dt, lim, work):
    """One control period of the run whose state is the :data:`STATE` record ``st``:
    ``plant = (par, pi, flags)`` its core parameters (``Model.kpar``, row, flags), forces F
    (n_sub, 3) (N) of each step, the disturbance rows D (n_sub, 3) (N) at the ``n_sub`` integration
    instants of step ``dt`` (s), ``lim`` its :data:`rps3_mj.sim.status.LIMITS` record, ``work``
    from :func:`scratch`. Returns a :class:`~rps3_mj.sim.status.Status` code (0: the run goes
    on); after a failure ``st`` holds the failing state (x, x', and l where the period got
    that far). The forces may change from step to step (a delay, a force-rate limit)."""
    par, pi, flags = plant
    n_sub = D.shape[0]
    h = 0.5 * dt
    h6 = dt / 6.0
    sx, sv, sa = st["x"], st["xd"], st["act"]
    x = (sx[0], sx[1], sx[2])
    v = (sv[0], sv[1], sv[2])
    Jr, Mr, bx = st["J"], st["Mx"], st["bx"]
    tau = st["tau"]
    lag = tau > 0.0
    rt = 1.0 / tau if lag else 0.0
    for i in range(n_sub):
        if lag:  # the actuator state a' = (u - a) / tau, integrated with the plant
            a = (sa[0], sa[1], sa[2])
            cmd = (F[i, 0], F[i, 1], F[i, 2])
            k1 = ((cmd[0] - a[0]) * rt, (cmd[1] - a[1]) * rt, (cmd[2] - a[2]) * rt)
            f2 = (a[0] + h * k1[0], a[1] + h * k1[1], a[2] + h * k1[2])
            k2 = ((cmd[0] - f2[0]) * rt, (cmd[1] - f2[1]) * rt, (cmd[2] - f2[2]) * rt)
            f3 = (a[0] + h * k2[0], a[1] + h * k2[1], a[2] + h * k2[2])
            k3 = ((cmd[0] - f3[0]) * rt, (cmd[1] - f3[1]) * rt, (cmd[2] - f3[2]) * rt)
            f4 = (a[0] + dt * k3[0], a[1] + dt * k3[1], a[2] + dt * k3[2])
            k4 = ((cmd[0] - f4[0]) * rt, (cmd[1] - f4[1]) * rt, (cmd[2] - f4[2]) * rt)
            for c in range(3):
                sa[c] = a[c] + h6 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
            u = (a[0] + D[i, 0], a[1] + D[i, 1], a[2] + D[i, 2])
            u2 = (f2[0] + D[i, 0], f2[1] + D[i, 1], f2[2] + D[i, 2])
            u3 = (f3[0] + D[i, 0], f3[1] + D[i, 1], f3[2] + D[i, 2])
            u4 = (f4[0] + D[i, 0], f4[1] + D[i, 1], f4[2] + D[i, 2])
        else:
            u = (F[i, 0] + D[i, 0], F[i, 1] + D[i, 1], F[i, 2] + D[i, 2])
            u2 = u
            u3 = u
            u4 = u
        if i == 0:
            J = ((Jr[0], Jr[1], Jr[2]), (Jr[3], Jr[4], Jr[5]), (Jr[6], Jr[7], Jr[8]))
            Mx = ((Mr[0], Mr[1], Mr[2]), (Mr[3], Mr[4], Mr[5]), (Mr[6], Mr[7], Mr[8]))
            rhs = (
                J[0][0] * u[0] + J[1][0] * u[1] + J[2][0] * u[2] - bx[0],
                J[0][1] * u[0] + J[1][1] * u[1] + J[2][1] * u[2] - bx[1],
                J[0][2] * u[0] + J[1][2] * u[1] + J[2][2] * u[2] - bx[2],
            )
            a1, ok = _solve3(Mx, rhs)
            if not ok:
                return _MODEL_FAILED
        else:
            a1 = _forward(par, pi, flags, x, v, u, work)
        x2 = (x[0] + h * v[0], x[1] + h * v[1], x[2] + h * v[2])
        v2 = (v[0] + h * a1[0], v[1] + h * a1[1], v[2] + h * a1[2])
        a2 = _forward(par, pi, flags, x2, v2, u2, work)
        x3 = (x[0] + h * v2[0], x[1] + h * v2[1], x[2] + h * v2[2])
        v3 = (v[0] + h * a2[0], v[1] + h * a2[1], v[2] + h * a2[2])
        a3 = _forward(par, pi, flags, x3, v3, u3, work)
        x4 = (x[0] + dt * v3[0], x[1] + dt * v3[1], x[2] + dt * v3[2])
        v4 = (v[0] + dt * a3[0], v[1] + dt * a3[1], v[2] + dt * a3[2])
        a4 = _forward(par, pi, flags, x4, v4, u4, work)
        x = (
            x[0] + h6 * (v[0] + 2.0 * v2[0] + 2.0 * v3[0] + v4[0]),
            x[1] + h6 * (v[1] + 2.0 * v2[1] + 2.0 * v3[1] + v4[1]),
            x[2] + h6 * (v[2] + 2.0 * v2[2] + 2.0 * v3[2] + v4[2]),
        )
        v = (
            v[0] + h6 * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0]),
            v[1] + h6 * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1]),
            v[2] + h6 * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2]),
        )
        code = status.task_status(x, v)  # after every RK4 step (the forward model's domain)
        if code != _RUNNING:
            for c in range(3):
                sx[c] = x[c]
                sv[c] = v[c]
            return code
    for c in range(3):
        sx[c] = x[c]
        sv[c] = v[c]
    det = terms(par, pi, flags, st, work)
    return status.state_status(sx, sv, st["l"], det, st["det0"], 0.0, lim)


def _advance_runs(plant, pof, st, F, D, idx, dt, lim, codes):
    par, flags = plant
    work = scratch()
    for j in idx:
        codes[j] = period((par, pof[j], flags), st[j], F[j], D[j], dt, lim[j], work)


def _advance_factory(digest):
    def advance_runs(plant, pof, st, F, D, idx, dt, lim, codes):
        if digest == 0:
            return
        _advance_runs(plant, pof, st, F, D, idx, dt, lim, codes)

    return advance_runs


_JITABLE: list[Callable[..., Any]] = [_solve3, _forward, terms, period, scratch, _advance_runs]


def register_jitables() -> None:
    """Make :func:`period` and its helpers callable from compiled kernels."""
    from rps3_mj.model import jit

    core.register_jitables()
    status.register_jitables()
    jit.register(_JITABLE, llvm_inline=True)


_compiled: list[Any] = []


def advance(
    plant: tuple[NDArray, int],
    pof: NDArray[np.int64],
    st: NDArray[np.void],
    F: NDArray,
    D: NDArray,
    idx: NDArray,
    dt: float,
    lim: NDArray[np.void],
) -> NDArray[np.int64]:
    """:func:`period` for the runs ``idx`` of the (B,) :data:`STATE` array ``st``:
    ``plant = (par, flags)``, ``pof`` (B,) each run's parameter row, F (B, 3) forces (N)
    held over the period,
    D (B, n_sub, 3) disturbance rows (N), ``lim`` (B,) LIMITS. Returns (B,) codes (0 for the
    runs not in ``idx``). Compiled on the numba backend, plain Python otherwise."""
    codes = np.zeros(st.shape[0], dtype=np.int64)
    args = (
        plant,
        pof,
        st,
        np.ascontiguousarray(np.broadcast_to(np.asarray(F, dtype=float)[:, None], D.shape)),
        np.ascontiguousarray(D, dtype=float),
        np.ascontiguousarray(idx, dtype=np.int64),
        float(dt),
        lim,
        codes,
    )
    if core.active_backend() != "numba":
        _advance_runs(*args)
        return codes
    if not _compiled:
        from rps3_mj.model import jit

        register_jitables()
        deps = (core, status, sys.modules[__name__])
        _compiled.append(jit.compile_cached(_advance_factory, deps))
    _compiled[0](*args)
    return codes
