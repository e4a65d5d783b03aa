"""Feedback-linearization (FL) and sliding-mode (SMC) tracking controllers, eqs. (40)-(44).

Both controllers impose a task-space error dynamics on ``e = x - x_r``, x = (phi, theta, Zc)
(rad, rad, m), map the commanded task acceleration to the legs and apply the computed-torque
law of eq. (42) with the CONTROLLER's own model parameters (which may differ from the
plant's: the uncertainty study):

    x_ddot* = x_ddot_r + e_ddot*
    S_dot*  = J_x x_ddot* + J_x_dot x_dot          (J_x = dl/dx, leg kinematics)
    F       = M~(q) S_dot* + V~(q, S)              (eq. 42 with U absorbed in S_dot*)

* FL:  ``e_ddot* = -Kd e_dot - Kp e`` (per axis).
* SMC: the algebraic loop of eq. (44) solved as in ``shared/conventions.md``:
  ``e_ddot* = -(eta + gamma) e_dot - beta e sw(s e) - eps sw(s)``, ``s = e_dot + gamma e``
  (eq. 41). Because ``e sgn(s e) = |e| sgn(s)``, this is implemented as
  ``-(eta + gamma) e_dot - (beta |e| + eps) sw(s)`` with a single switching function ``sw``
  (exactly eq. 44 for ``sign``; the natural smoothing for the others).

Lyapunov (eqs. 48-50, redone): with ``s' = -eta e_dot - (beta |e| + eps) sgn(s) - f`` and
``e_dot = s - gamma e``,

    s s' = -eta s^2 + eta gamma s e - beta |s e| - eps |s| - f s
        <= -eta s^2 - (eps - |f|) |s|      if beta >= eta gamma.

The paper states only ``beta > eta``, which suffices for the proof only when gamma <= 1; the
gains are checked against both. ``d|s|/dt <= -eta |s| - (eps - f_m)`` then bounds the time to
reach ``|s| <= Phi`` (:meth:`SlidingModeController.reaching_time_bound`).

A controller is a callable ``(t, state, reference) -> F`` without hidden state; ``compute``
returns the internals (s, e, x_ddot*, S_dot*) as a :class:`ControlOutput`. Actuator limits
are applied by the plant (``rps3_mj.simulate``), not here.

:class:`TaskModel` evaluates the reduced model for ONE state in a few hundred microseconds
(the batched reference implementation in ``rps3_mj.dynamics`` validates every input and is
~30x slower); ``tests/test_controllers.py`` checks it against ``rps3_mj.dynamics`` and
``rps3_mj.kinematics``. Nothing here imports MuJoCo.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.kinematics import LEG_ANGLES
from rps3_mj.params import Params
from rps3_mj.trajectories import ReferenceSample

__all__ = [
    "TaskState",
    "TaskModel",
    "ModelTerms",
    "Switching",
    "FLGains",
    "SMCGains",
    "ControlOutput",
    "Controller",
    "FeedbackLinearization",
    "SlidingModeController",
    "matched_perturbation_bound",
]

_AXES = ("phi", "theta", "Zc")


# --------------------------------------------------------------------------------------------
# state
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TaskState:
    """Measured task-space state of the platform.

    Attributes:
        x: (3,) [phi, theta (rad), Zc (m)], base frame, Euler x-y-z.
        xd: (3,) their time derivatives (rad/s, m/s).
    """

    x: NDArray[np.float64]
    xd: NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# fast single-state model
# --------------------------------------------------------------------------------------------
class ModelTerms(NamedTuple):
    """Model quantities at one state (x, x_dot); see :meth:`TaskModel.terms`.

    Attributes:
        q: (6,) pose [Xc, Yc, Zc, phi, theta, psi]; qd: (6,) its rates (Euler-angle rates).
        l: (3,) leg lengths (m); S: (3,) leg rates (m/s).
        J: (3, 3) task Jacobian J_x = dl/dx; Jd_xd: (3,) ``J_x_dot x_dot`` (m/s^2), the leg
            accelerations at zero task acceleration.
        Mx: (3, 3) task-space mass matrix ``Q^T M Q`` (Q = dq/dx); bx: (3,) task-space bias
            (velocity and gravity) forces: ``Mx x_ddot + bx = J_x^T F``.
    """

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    l: NDArray[np.float64]
    S: NDArray[np.float64]
    J: NDArray[np.float64]
    Jd_xd: NDArray[np.float64]
    Mx: NDArray[np.float64]
    bx: NDArray[np.float64]


Vec3 = tuple[float, float, float]


def _cross3(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot3(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _matvec(M, v) -> Vec3:
    return (_dot3(M[0], v), _dot3(M[1], v), _dot3(M[2], v))


def _vecmat(v, M) -> Vec3:
    """Row vector times matrix: ``v^T M``."""
    return (v[0] * M[0][0] + v[1] * M[1][0] + v[2] * M[2][0],
            v[0] * M[0][1] + v[1] * M[1][1] + v[2] * M[2][1],
            v[0] * M[0][2] + v[1] * M[1][2] + v[2] * M[2][2])


def _matmul(A, B):
    return (_vecmat(A[0], B), _vecmat(A[1], B), _vecmat(A[2], B))


def _inv3(A):
    """Inverse of a 3x3 matrix by cofactors (rows as tuples)."""
    (a, b, c), (d, e, f), (g, h, i) = A
    c0, c1, c2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c0 + b * c1 + c * c2
    if det == 0.0 or not math.isfinite(det):
        raise ZeroDivisionError("singular 3x3 matrix")
    k = 1.0 / det
    return ((c0 * k, (c * h - b * i) * k, (b * f - c * e) * k),
            (c1 * k, (a * i - c * g) * k, (c * d - a * f) * k),
            (c2 * k, (b * g - a * h) * k, (a * e - b * d) * k))


class TaskModel:
    """The reduced dynamics in the independent coordinates x = (phi, theta, Zc), one state.

    Equivalent to eq. (36) (``M~ S' + V~ = F``) written in task space,
    ``Mx(x) x'' + bx(x, x') = J_x^T F``, with ``M~ = J_x^-T Mx J_x^-1`` and
    ``V~ = J_x^-T bx - M~ J_x_dot x'``. Derived as in ``rps3_mj.dynamics`` (body-frame kinetic
    energy, Euler's equations projected on the Euler-angle rates, massless legs) with the
    dependent coordinates (Xc, Yc, psi) eliminated through the plane constraints
    ``u_i . B_i = 0``. No input validation (hot loop): call only on feasible states.

    Args:
        params: model parameters (the plant's for a plant, the controller's for a controller).
    """

    def __init__(self, params: Params) -> None:
        self.params = params
        self._cs = [(math.cos(a), math.sin(a)) for a in LEG_ANGLES]
        self._Pxy = [(params.R * ca, params.R * sa) for ca, sa in self._cs]
        self._uxy = [(-sa, ca) for ca, sa in self._cs]     # revolute axes u_i (u_iz = 0)
        self._Ivec = (params.Ixx, params.Iyy, params.Izz)

    def terms(self, x: ArrayLike, xd: ArrayLike) -> ModelTerms:
        """All model quantities at (x, x_dot); x (3,) [rad, rad, m], xd (3,) [rad/s, rad/s, m/s].

        Written with Python scalars (3-vectors as tuples): on 3x3 data that is ~10x faster
        than NumPy's per-call overhead.
        """
        p = self.params
        phi, theta, z = float(x[0]), float(x[1]), float(x[2])
        xd0, xd1, xd2 = float(xd[0]), float(xd[1]), float(xd[2])
        sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
        psi = math.atan2(-sf * st, cf + ct)
        sp, cp = math.sin(psi), math.cos(psi)
        T = ((ct * cp, -ct * sp, st),
             (cf * sp + sf * st * cp, cf * cp - sf * st * sp, -sf * ct),
             (sf * sp - cf * st * cp, sf * cp + cf * st * sp, cf * ct))
        E = ((1.0, 0.0, st), (0.0, cf, -sf * ct), (0.0, sf, cf * ct))
        C = (0.5 * p.r * (T[0][0] - T[1][1]), -p.r * T[1][0], z)
        r = p.r
        rho = [(r * (T[0][0] * ca + T[0][1] * sa), r * (T[1][0] * ca + T[1][1] * sa),
                r * (T[2][0] * ca + T[2][1] * sa)) for ca, sa in self._cs]
        # plane constraints u_i . B_i = 0: rows [u_i^T, (rho_i x u_i)^T E] in q order
        A_y, A_x = [], []
        for (ux, uy), rh in zip(self._uxy, rho):
            cu = _cross3(rh, (ux, uy, 0.0))
            ar = _vecmat(cu, E)                      # d/d(phi, theta, psi)
            A_y.append((ux, uy, ar[2]))              # columns Xc, Yc, psi
            A_x.append((ar[0], ar[1], 0.0))          # columns phi, theta, Zc
        Ayi = _inv3(A_y)
        Q_y = [tuple(-v for v in _vecmat(row, A_x)) for row in Ayi]   # d(Xc, Yc, psi)/dx
        Qt = (Q_y[0], Q_y[1], (0.0, 0.0, 1.0))      # dC/dx
        Qr = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), Q_y[2])   # d eul/dx
        xdv = (xd0, xd1, xd2)
        Cd = _matvec(Qt, xdv)
        eul_d = _matvec(Qr, xdv)
        fd, td, pd = eul_d
        w = _matvec(E, eul_d)                        # base-frame angular velocity
        a0 = (td * pd * ct,                          # E_dot eul_dot, eq. (3)
              -fd * td * sf - fd * pd * cf * ct + td * pd * sf * st,
              fd * td * cf - fd * pd * sf * ct - td * pd * cf * st)
        w_rho = [_cross3(w, rh) for rh in rho]
        ww_rho = [_cross3(w, v) for v in w_rho]
        bias = [ux * (ar[0] + b[0]) + uy * (ar[1] + b[1])
                for (ux, uy), ar, b in zip(self._uxy, (_cross3(a0, rh) for rh in rho), ww_rho)]
        c_y = tuple(-_dot3(row, bias) for row in Ayi)    # (Xc'', Yc'', psi'') at x'' = 0
        c_t = (c_y[0], c_y[1], 0.0)
        # legs
        alpha0 = (a0[0] + E[0][2] * c_y[2], a0[1] + E[1][2] * c_y[2], a0[2] + E[2][2] * c_y[2])
        Qr_E = _matmul(E, Qr)                        # omega = Qr_E x_dot
        l, S, Jd_xd, J = [], [], [], []
        for P, rh, wr, wwr in zip(self._Pxy, rho, w_rho, ww_rho):
            L = (C[0] + rh[0] - P[0], C[1] + rh[1] - P[1], C[2] + rh[2])
            li = math.sqrt(_dot3(L, L))
            n = (L[0] / li, L[1] / li, L[2] / li)
            rn = _cross3(rh, n)
            J.append(tuple(a + b for a, b in zip(_vecmat(n, Qt), _vecmat(rn, Qr_E))))
            Bd = (Cd[0] + wr[0], Cd[1] + wr[1], Cd[2] + wr[2])
            Si = _dot3(n, Bd)
            ar = _cross3(alpha0, rh)
            Bdd0 = (c_t[0] + ar[0] + wwr[0], c_t[1] + ar[1] + wwr[1], ar[2] + wwr[2])
            l.append(li)
            S.append(Si)
            Jd_xd.append(_dot3(n, Bdd0) + (_dot3(Bd, Bd) - Si * Si) / li)
        # dynamics: M = blockdiag(m I, Eb^T I Eb), V = [m g ez, Eb^T (I Eb_dot eul' + wb x I wb)]
        Ix, Iy, Iz = self._Ivec
        Tt = tuple(zip(*T))
        Eb = _matmul(Tt, E)
        EbQ = _matmul(Eb, Qr)                        # omega_b = EbQ x_dot
        IEbQ = tuple(tuple(Ii * v for v in row) for Ii, row in zip(self._Ivec, EbQ))
        wb = _matvec(Tt, w)
        ab0 = _matvec(Tt, a0)
        Iwb = (Ix * wb[0], Iy * wb[1], Iz * wb[2])
        cw = _cross3(wb, Iwb)
        Ebc = (Eb[0][2] * c_y[2], Eb[1][2] * c_y[2], Eb[2][2] * c_y[2])   # Eb c_r
        tau = (Ix * (ab0[0] + Ebc[0]) + cw[0], Iy * (ab0[1] + Ebc[1]) + cw[1],
               Iz * (ab0[2] + Ebc[2]) + cw[2])
        m_p = p.m_p
        Qtt = tuple(zip(*Qt))
        EbQt = tuple(zip(*EbQ))
        IEbQt = tuple(zip(*IEbQ))
        Mx = [[m_p * _dot3(Qtt[i], Qtt[j]) + _dot3(EbQt[i], IEbQt[j])
               for j in range(3)] for i in range(3)]
        ft = (m_p * c_t[0], m_p * c_t[1], m_p * p.g)
        bx = [_dot3(Qtt[i], ft) + _dot3(EbQt[i], tau) for i in range(3)]
        q = np.array([C[0], C[1], z, phi, theta, psi])
        qd = np.array([Cd[0], Cd[1], Cd[2], fd, td, pd])
        return ModelTerms(q, qd, np.array(l), np.array(S), np.array(J), np.array(Jd_xd),
                          np.array(Mx), np.array(bx))

    def forward(self, x: ArrayLike, xd: ArrayLike, F: ArrayLike) -> NDArray[np.float64]:
        """Task acceleration x'' (3,) (rad/s^2, m/s^2) under leg forces F (3,) (N)."""
        m = self.terms(x, xd)
        return np.linalg.solve(m.Mx, m.J.T @ np.asarray(F, dtype=float) - m.bx)

    @staticmethod
    def reduced(m: ModelTerms) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(M~ (3, 3) kg, V~ (3,) N)`` of eq. (36) from :meth:`terms`."""
        Jinv = np.linalg.inv(m.J)
        Mt = Jinv.T @ m.Mx @ Jinv
        return Mt, Jinv.T @ m.bx - Mt @ m.Jd_xd


# --------------------------------------------------------------------------------------------
# gains
# --------------------------------------------------------------------------------------------
class Switching(str, enum.Enum):
    """Switching function ``sw(s)`` of the SMC law, per axis with boundary-layer width Phi.

    * ``SIGN``: ``sgn(s)`` (eq. 44 exactly; chatters at the control rate).
    * ``SATURATION``: ``clip(s / Phi, -1, 1)`` (boundary layer ``|s| <= Phi``).
    * ``SIGMOID``: ``tanh(s / Phi)``.
    """

    SIGN = "sign"
    SATURATION = "saturation"
    SIGMOID = "sigmoid"

    def __call__(self, s: NDArray[np.float64], width: NDArray[np.float64]) -> NDArray[np.float64]:
        if self is Switching.SIGN:
            return np.sign(s)
        if self is Switching.SATURATION:
            return np.clip(s / width, -1.0, 1.0)
        return np.tanh(s / width)


def _triple(value: float | ArrayLike, name: str, *, positive: bool = True) -> tuple[float, ...]:
    """A per-axis gain as a tuple of 3 finite floats (a scalar is broadcast)."""
    a = np.broadcast_to(np.asarray(value, dtype=float), (3,)) if np.ndim(value) == 0 \
        else np.asarray(value, dtype=float)
    if a.shape != (3,):
        raise ValueError(f"{name} must be a scalar or 3 values (phi, theta, Zc), got shape "
                         f"{a.shape}")
    if not np.all(np.isfinite(a)) or (positive and np.any(a <= 0.0)):
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''} per axis, "
                         f"got {a.tolist()}")
    return tuple(float(v) for v in a)


@dataclass(frozen=True)
class FLGains:
    """PD gains of the FL law ``e_ddot* = -Kd e_dot - Kp e`` per axis (phi, theta, Zc).

    Attributes:
        kp: (3,) stiffness (1/s^2); kd: (3,) damping (1/s). Scalars are broadcast.
    """

    kp: tuple[float, float, float]
    kd: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _triple(self.kp, "FLGains.kp"))
        object.__setattr__(self, "kd", _triple(self.kd, "FLGains.kd"))

    @classmethod
    def critically_damped(cls, omega: float | ArrayLike) -> "FLGains":
        """``Kp = omega^2, Kd = 2 omega`` (double pole at -omega, 1/s)."""
        w = np.asarray(_triple(omega, "omega"))
        return cls(kp=tuple(w**2), kd=tuple(2.0 * w))


@dataclass(frozen=True)
class SMCGains:
    """Gains of the SMC law (eqs. 41, 44) per axis (phi, theta, Zc); scalars are broadcast.

    Attributes:
        gamma: (3,) sliding-surface slope, ``s = e_dot + gamma e`` (1/s).
        eta: (3,) linear reaching gain (1/s).
        beta: (3,) error-proportional switching gain (1/s^2).
        eps: (3,) constant switching gain (rad/s^2, rad/s^2, m/s^2); must exceed the bound
            f_m of the matched perturbation (checked by :class:`SlidingModeController`).
        boundary: (3,) boundary-layer width Phi of ``sw`` (rad/s, rad/s, m/s); unused by
            ``SIGN``.
        switching: the switching function.

    Raises:
        ValueError: a gain not positive, ``beta <= eta`` (paper's condition), or
            ``beta < eta gamma`` (needed by the Lyapunov proof, see the module docstring).
    """

    gamma: tuple[float, float, float]
    eta: tuple[float, float, float]
    beta: tuple[float, float, float]
    eps: tuple[float, float, float]
    boundary: tuple[float, float, float] = (0.05, 0.05, 0.05)
    switching: Switching = Switching.SATURATION

    def __post_init__(self) -> None:
        for name in ("gamma", "eta", "beta", "eps", "boundary"):
            object.__setattr__(self, name, _triple(getattr(self, name), f"SMCGains.{name}"))
        object.__setattr__(self, "switching", Switching(self.switching))
        for k, ax in enumerate(_AXES):
            g, eta, beta = self.gamma[k], self.eta[k], self.beta[k]
            if not beta > eta:
                raise ValueError(f"SMCGains: beta > eta required (paper, eq. 44) on {ax}, got "
                                 f"beta = {beta:g}, eta = {eta:g}")
            if beta < eta * g:
                raise ValueError(
                    f"SMCGains: beta >= eta * gamma required for dV/dt < 0 on {ax} (the "
                    f"paper's beta > eta suffices only for gamma <= 1), got beta = {beta:g} < "
                    f"eta * gamma = {eta * g:g}")


# --------------------------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlOutput:
    """What a controller computed at one sample.

    Attributes:
        F: (3,) leg forces (N), before any actuator limit of the plant.
        e: (3,) task error x - x_r (rad, rad, m); e_dot: (3,) its rate.
        s: (3,) sliding variables e_dot + gamma e (SMC; NaN for FL).
        xdd_star: (3,) commanded task acceleration x_ddot_r + e_ddot* (rad/s^2, m/s^2).
        S_dot_star: (3,) commanded leg accelerations J_x x_ddot* + J_x_dot x_dot (m/s^2).
    """

    F: NDArray[np.float64]
    e: NDArray[np.float64]
    e_dot: NDArray[np.float64]
    s: NDArray[np.float64]
    xdd_star: NDArray[np.float64]
    S_dot_star: NDArray[np.float64]


class Controller(Protocol):
    """The controller interface used by the plants."""

    name: str
    params: Params

    def compute(self, t: float, state: TaskState, reference: ReferenceSample) -> ControlOutput:
        ...

    def __call__(self, t: float, state: TaskState, reference: ReferenceSample) -> NDArray:
        ...

    def describe(self) -> dict:
        ...


class _ComputedTorque:
    """Shared part of FL and SMC: e_ddot* -> x_ddot* -> S_dot* -> F = M~ S_dot* + V~."""

    name = ""
    _gains_type: type = object

    def __init__(self, params: Params, gains: object) -> None:
        if not isinstance(params, Params):
            raise TypeError(f"params must be a rps3_mj.Params, got {type(params).__name__}")
        if not isinstance(gains, self._gains_type):
            raise TypeError(f"gains must be {self._gains_type.__name__}, got "
                            f"{type(gains).__name__}")
        self.params = params
        self.gains = gains
        self._model = TaskModel(params)

    def _error_acceleration(self, e: NDArray, e_dot: NDArray) -> tuple[NDArray, NDArray]:
        raise NotImplementedError

    def compute(self, t: float, state: TaskState, reference: ReferenceSample) -> ControlOutput:
        """Leg forces and internals at time t (s) for the measured state and the reference."""
        x = np.asarray(state.x, dtype=float)
        xd = np.asarray(state.xd, dtype=float)
        e = x - np.asarray(reference.x, dtype=float)
        e_dot = xd - np.asarray(reference.xd, dtype=float)
        edd, s = self._error_acceleration(e, e_dot)
        xdd_star = np.asarray(reference.xdd, dtype=float) + edd
        m = self._model.terms(x, xd)
        S_dot_star = m.J @ xdd_star + m.Jd_xd
        Mt, Vt = TaskModel.reduced(m)
        F = Mt @ S_dot_star + Vt
        return ControlOutput(F=F, e=e, e_dot=e_dot, s=s, xdd_star=xdd_star,
                             S_dot_star=S_dot_star)

    def __call__(self, t: float, state: TaskState, reference: ReferenceSample) -> NDArray:
        """Leg forces F (3,) (N); see :meth:`compute`."""
        return self.compute(t, state, reference).F


class FeedbackLinearization(_ComputedTorque):
    """Computed-torque FL, eq. (42) with ``e_ddot* = -Kd e_dot - Kp e``.

    With an exact model and no disturbance each axis obeys ``e'' + Kd e' + Kp e = 0``.

    Args:
        params: the controller's model parameters.
        gains: PD gains.
    """

    name = "fl"
    _gains_type = FLGains

    def __init__(self, params: Params, gains: FLGains) -> None:
        super().__init__(params, gains)
        self._kp = np.array(gains.kp)
        self._kd = np.array(gains.kd)

    def _error_acceleration(self, e: NDArray, e_dot: NDArray) -> tuple[NDArray, NDArray]:
        return -self._kd * e_dot - self._kp * e, np.full(3, np.nan)

    def describe(self) -> dict:
        """JSON-ready description (name, gains, model params)."""
        return {"controller": self.name, "kp": list(self.gains.kp), "kd": list(self.gains.kd),
                "model_params": self.params.to_dict()}


class SlidingModeController(_ComputedTorque):
    """SMC of eqs. (41)-(44), loop of eq. (44) solved (see the module docstring).

    Args:
        params: the controller's model parameters.
        gains: SMC gains (conditions on beta checked by :class:`SMCGains`).
        perturbation_bound: (3,) bound f_m on the matched perturbation (task-space
            acceleration, rad/s^2, rad/s^2, m/s^2), e.g. from
            :func:`matched_perturbation_bound`; ``eps > f_m`` is then required per axis.
            ``None`` skips the check (no disturbance considered).

    Attributes:
        margin: (3,) ``eps / f_m`` (inf without a bound).

    Raises:
        ValueError: ``eps <= f_m`` on some axis.
    """

    name = "smc"
    _gains_type = SMCGains

    def __init__(self, params: Params, gains: SMCGains, *,
                 perturbation_bound: ArrayLike | None = None) -> None:
        super().__init__(params, gains)
        self._gamma = np.array(gains.gamma)
        self._eta = np.array(gains.eta)
        self._beta = np.array(gains.beta)
        self._eps = np.array(gains.eps)
        self._width = np.array(gains.boundary)
        if perturbation_bound is None:
            self.perturbation_bound = None
            self.margin = np.full(3, np.inf)
        else:
            fm = np.asarray(_triple(perturbation_bound, "perturbation_bound", positive=False))
            if np.any(fm < 0.0):
                raise ValueError(f"perturbation_bound must be >= 0, got {fm.tolist()}")
            bad = ~(self._eps > fm)
            if np.any(bad):
                k = int(np.argmax(bad))
                raise ValueError(
                    f"SMC requires eps > f_m (eq. 44) on every axis: on {_AXES[k]} eps = "
                    f"{self._eps[k]:g} <= f_m = {fm[k]:g}; raise SMCGains.eps above the "
                    f"perturbation bound")
            self.perturbation_bound = fm
            with np.errstate(divide="ignore"):
                self.margin = np.where(fm > 0.0, self._eps / np.maximum(fm, 1e-300), np.inf)

    def sliding_variable(self, e: ArrayLike, e_dot: ArrayLike) -> NDArray[np.float64]:
        """``s = e_dot + gamma e`` (eq. 41), (..., 3)."""
        return np.asarray(e_dot, dtype=float) + self._gamma * np.asarray(e, dtype=float)

    def _error_acceleration(self, e: NDArray, e_dot: NDArray) -> tuple[NDArray, NDArray]:
        s = e_dot + self._gamma * e
        sw = self.gains.switching(s, self._width)
        edd = -(self._eta + self._gamma) * e_dot - (self._beta * np.abs(e) + self._eps) * sw
        return edd, s

    def reaching_time_bound(self, s0: ArrayLike, *,
                            f_m: ArrayLike | None = None) -> NDArray[np.float64]:
        """Upper bound (3,) (s) on the time for |s| to fall from |s0| to the boundary layer.

        From ``d|s|/dt <= -eta |s| - c`` with ``c = eps - f_m`` (outside the layer every
        switching function used here is at least ``sw(Phi)``; for ``SIGN`` and
        ``SATURATION`` that is 1, for ``SIGMOID`` tanh(1), which scales c):
        ``t_r = ln((|s0| + c/eta) / (Phi + c/eta)) / eta`` (0 if already inside; for SIGN the
        target is s = 0).

        Args:
            s0: (3,) initial sliding variables.
            f_m: (3,) perturbation bound (default: the one given at construction, else 0).
        """
        s0 = np.abs(np.asarray(s0, dtype=float))
        fm = (self.perturbation_bound if self.perturbation_bound is not None else np.zeros(3)) \
            if f_m is None else np.asarray(f_m, dtype=float)
        level = {Switching.SIGN: 1.0, Switching.SATURATION: 1.0,
                 Switching.SIGMOID: math.tanh(1.0)}[self.gains.switching]
        c = level * self._eps - fm
        if np.any(c <= 0.0):
            return np.full(3, np.inf)
        target = np.zeros(3) if self.gains.switching is Switching.SIGN else self._width
        r = c / self._eta
        return np.where(s0 > target, np.log((s0 + r) / (target + r)) / self._eta, 0.0)

    def describe(self) -> dict:
        """JSON-ready description (name, gains, perturbation bound and margin, model params)."""
        g = self.gains
        return {"controller": self.name, "gamma": list(g.gamma), "eta": list(g.eta),
                "beta": list(g.beta), "eps": list(g.eps), "boundary": list(g.boundary),
                "switching": g.switching.value,
                "perturbation_bound": (None if self.perturbation_bound is None
                                       else self.perturbation_bound.tolist()),
                "eps_margin": [float(v) for v in self.margin],
                "model_params": self.params.to_dict()}


def matched_perturbation_bound(params: Params, x: ArrayLike, xd: ArrayLike,
                               peak_force: ArrayLike) -> NDArray[np.float64]:
    """Bound f_m (3,) of the task acceleration caused by a leg-force disturbance.

    Under the computed-torque law an additive leg force d shifts the task acceleration by
    ``Mx^-1 J_x^T d`` (eq. 38 mapped to task space). Since this is linear in d, the peak over
    ``d(t) = w(t) * peak_force`` with ``|w| <= 1`` is reached at ``+-peak_force``. The bound
    is the per-axis maximum of ``|Mx^-1 J_x^T peak_force|`` over the given states (use the
    reference samples of a scenario), evaluated with the controller's ``params``.

    Args:
        params: model parameters.
        x, xd: (N, 3) states at which to evaluate.
        peak_force: (3,) disturbance leg forces at their peak (N).
    """
    X = np.atleast_2d(np.asarray(x, dtype=float))
    XD = np.broadcast_to(np.asarray(xd, dtype=float), X.shape)
    d = np.asarray(peak_force, dtype=float)
    model = TaskModel(params)
    out = np.zeros(3)
    for xi, xdi in zip(X, XD):
        m = model.terms(xi, xdi)
        out = np.maximum(out, np.abs(np.linalg.solve(m.Mx, m.J.T @ d)))
    return out
