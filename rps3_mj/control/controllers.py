"""Feedback-linearization (FL) and sliding-mode (SMC) tracking controllers, eqs. (40)-(44).

Both controllers impose a task-space error dynamics on ``e = x - x_r``, x = (phi, theta, Zc)
(rad, rad, m), map the commanded task acceleration to the legs and apply the computed-torque
law of eq. (42) with the CONTROLLER's own model parameters (which may differ from the
plant's: the uncertainty study):

    x_ddot* = x_ddot_r + e_ddot*
    S_dot*  = J_x x_ddot* + J_x_dot x_dot          (J_x = dl/dx, leg kinematics)
    F       = M~(q) S_dot* + V~(q, S)              (eq. 42 with U absorbed in S_dot*)

* FL:  ``e_ddot* = -Kd e_dot - Kp e`` (per axis).
* SMC: the algebraic loop of eq. (44) solved in closed form:
  ``e_ddot* = -(eta + gamma) e_dot - beta e sw(s e) - eps sw(s)``, ``s = e_dot + gamma e``
  (eq. 41). Because ``e sgn(s e) = |e| sgn(s)``, this is implemented as
  ``-(eta + gamma) e_dot - (beta |e| + eps) sw(s)`` with a single switching function ``sw``
  (exactly eq. 44 for ``sign``; the natural smoothing for the others).

Lyapunov (eqs. 48-50, redone): with ``s' = -eta e_dot - (beta |e| + eps) sgn(s) - f`` and
``e_dot = s - gamma e``,

    s s' = -eta s^2 + eta gamma s e - beta ``|s e|`` - eps ``|s|`` - f s
        <= -eta s^2 - (eps - ``|f|``) ``|s|``      if beta >= eta gamma.

The paper states only ``beta > eta``, which suffices for the proof only when gamma <= 1; the
gains are checked against both. ``d|s|/dt <= -eta |s| - (eps - f_m)`` then bounds the time to
reach ``|s| <= Phi`` (:meth:`SlidingModeController.reaching_time_bound`).

A controller is a callable ``(t, state, reference) -> F`` without hidden state; ``compute``
returns the internals (s, e, x_ddot*, S_dot*) as a :class:`ControlOutput`. Actuator limits
are applied by the plant (:mod:`rps3_mj.sim.loop`), not here.

Batches: ``compute`` takes one state ``x, xd`` (3,) or a batch (B, 3) (any leading dimensions),
references with leading dimensions, per-run gains (gain arrays broadcastable to (B, 3)) and
per-run controller-model parameters (``params`` a sequence of B ``Params``); everything is
evaluated in one vectorized call of the physics core (:mod:`rps3_mj.model.core`: J_x, J_x' x',
M~, V~ and ``F = M~ S_dot* + V~`` at once). The single-state call is the B = 1 case with the
same outputs. :class:`TaskModel` (re-exported here) is the adapter over the same core. Nothing
here imports MuJoCo.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.control import law
from rps3_mj.control.law import LawSpec
from rps3_mj.control.references import ReferenceSample
from rps3_mj.model import core
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.model.params import Params

__all__ = [
    "ControlOutput",
    "Controller",
    "FLGains",
    "FeedbackLinearization",
    "SMCGains",
    "SlidingModeController",
    "Switching",
    "TaskState",
    "law_group",
    "matched_perturbation_bound",
]

_AXES = X_NAMES
#: A per-axis gain as given: a scalar (broadcast), 3 values, or per-run arrays (..., 3).
GainLike = float | ArrayLike
#: A per-axis gain as stored: 3 floats, or a read-only per-run array (..., 3).
Gain = tuple[float, ...] | NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# state
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TaskState:
    """Measured task-space state of the platform.

    Attributes:
        x: (3,) or (..., 3) [phi, theta (rad), Zc (m)], base frame, Euler x-y-z.
        xd: (3,) or (..., 3) their time derivatives (rad/s, m/s).
    """

    x: NDArray[np.float64]
    xd: NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# gains
# --------------------------------------------------------------------------------------------
class Switching(enum.StrEnum):
    """Switching function ``sw(s)`` of the SMC law, per axis with boundary-layer width Phi.

    * ``SIGN``: ``sgn(s)`` (eq. 44 exactly; chatters at the control rate).
    * ``SATURATION``: ``clip(s / Phi, -1, 1)`` (boundary layer ``|s| <= Phi``).
    * ``SIGMOID``: ``tanh(s / Phi)``.
    """

    SIGN = "sign"
    SATURATION = "saturation"
    SIGMOID = "sigmoid"


def _triple(value: GainLike, name: str, *, positive: bool = True) -> Gain:
    """A per-axis gain: a tuple of 3 finite floats (a scalar is broadcast), or for per-run gains
    a read-only array of shape (..., 3) (trailing axis phi, theta, Zc)."""
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.shape == (3,):
        a = value.astype(float)
    else:
        a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.broadcast_to(a, (3,))
    if a.shape[-1:] != (3,):
        raise ValueError(
            f"{name} must be a scalar or 3 values (phi, theta, Zc) per run, got shape {a.shape}"
        )
    bad = ~np.isfinite(a) | ((a <= 0.0) if positive else False)
    if np.any(bad):
        i = tuple(int(v) for v in np.argwhere(bad)[0])
        where = f" (run {list(i[:-1])})" if a.ndim > 1 else ""
        raise ValueError(
            f"{name} must be finite{' and > 0' if positive else ''} per axis, "
            f"got {a.tolist() if a.ndim == 1 else float(a[i])} on "
            f"{_AXES[i[-1]]}{where}"
        )
    if a.ndim == 1:
        return tuple(float(v) for v in a)
    a = a.copy()
    a.setflags(write=False)
    return a


def _listed(value: GainLike) -> list[Any]:
    return list(value) if isinstance(value, tuple) else np.asarray(value).tolist()


@dataclass(frozen=True)
class FLGains:
    """PD gains of the FL law ``e_ddot* = -Kd e_dot - Kp e`` per axis (phi, theta, Zc).

    Attributes:
        kp: (3,) stiffness (1/s^2); kd: (3,) damping (1/s). Scalars are broadcast; per-run
            gains are arrays (..., 3) (kept as read-only arrays).
    """

    kp: Gain
    kd: Gain

    if TYPE_CHECKING:  # what the generated __init__ accepts (normalized by __post_init__)

        def __init__(self, kp: GainLike, kd: GainLike) -> None: ...

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _triple(self.kp, "FLGains.kp"))
        object.__setattr__(self, "kd", _triple(self.kd, "FLGains.kd"))

    @classmethod
    def critically_damped(cls, omega: float | ArrayLike) -> FLGains:
        """``Kp = omega^2, Kd = 2 omega`` (double pole at -omega, 1/s)."""
        w = np.asarray(_triple(omega, "omega"))
        if w.ndim == 1:
            return cls(kp=tuple(w**2), kd=tuple(2.0 * w))
        return cls(kp=w**2, kd=2.0 * w)


@dataclass(frozen=True)
class SMCGains:
    """Gains of the SMC law (eqs. 41, 44) per axis (phi, theta, Zc); scalars are broadcast.

    Per-run gains: any of them an array (..., 3); the conditions hold per run.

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

    gamma: Gain
    eta: Gain
    beta: Gain
    eps: Gain
    boundary: Gain = (0.05, 0.05, 0.05)
    switching: Switching = Switching.SATURATION

    if TYPE_CHECKING:  # what the generated __init__ accepts (normalized by __post_init__)

        def __init__(
            self,
            gamma: GainLike,
            eta: GainLike,
            beta: GainLike,
            eps: GainLike,
            boundary: GainLike = (0.05, 0.05, 0.05),
            switching: Switching | str = Switching.SATURATION,
        ) -> None: ...

    def __post_init__(self) -> None:
        for name in ("gamma", "eta", "beta", "eps", "boundary"):
            object.__setattr__(self, name, _triple(getattr(self, name), f"SMCGains.{name}"))
        object.__setattr__(self, "switching", Switching(self.switching))
        g, eta, beta = (np.asarray(v) for v in (self.gamma, self.eta, self.beta))
        g, eta, beta = np.broadcast_arrays(g, eta, beta)
        for bad, what in ((~(beta > eta), "beta > eta"), (beta < eta * g, "beta >= eta * gamma")):
            if np.any(bad):
                i = tuple(int(v) for v in np.argwhere(bad)[0])
                ax = _AXES[i[-1]] + (f" (run {list(i[:-1])})" if len(i) > 1 else "")
                b, e, gg = float(beta[i]), float(eta[i]), float(g[i])
                if what == "beta > eta":
                    raise ValueError(
                        f"SMCGains: beta > eta required (paper, eq. 44) on {ax}, "
                        f"got beta = {b:g}, eta = {e:g}"
                    )
                raise ValueError(
                    f"SMCGains: beta >= eta * gamma required for dV/dt < 0 on {ax} (the "
                    f"paper's beta > eta suffices only for gamma <= 1), got beta = {b:g} < "
                    f"eta * gamma = {e * gg:g}"
                )


# --------------------------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlOutput:
    """What a controller computed at one sample (for a batch: every field with the batch
    dimensions leading, e.g. (B, 3)).

    Attributes:
        F: (..., 3) leg forces (N), before any actuator limit of the plant.
        e: (..., 3) task error x - x_r (rad, rad, m); e_dot: (..., 3) its rate.
        s: (..., 3) sliding variables e_dot + gamma e (SMC; NaN for FL).
        xdd_star: (..., 3) commanded task acceleration x_ddot_r + e_ddot* (rad/s^2, m/s^2).
        S_dot_star: (..., 3) commanded leg accelerations J_x x_ddot* + J_x_dot x_dot (m/s^2).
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

    @property
    def params(self) -> Params | Sequence[Params]:
        """The controller's model parameters (one set, or one per run)."""
        ...

    def compute(self, t: float, state: TaskState, reference: ReferenceSample) -> ControlOutput: ...

    def __call__(
        self, t: float, state: TaskState, reference: ReferenceSample
    ) -> NDArray[np.float64]: ...

    def to_dict(self) -> dict[str, Any]: ...


# --------------------------------------------------------------------------------------------
# the task-space error laws: one source, compiled with numba or run as numpy (as the core)
# --------------------------------------------------------------------------------------------
_FL, _SMC = 0, 1
_SW_CODE = {"sign": 1, "saturation": 2, "sigmoid": 3}


def _law(kind: int, sw: int, e: Any, ed: Any, g0: Any, g1: Any, g2: Any, g3: Any, w: Any) -> Any:
    """``(e_ddot*, s)`` for one axis (scalars) or arrays alike.

    FL (kind 0): g0 = Kp, g1 = Kd: ``e_ddot* = -Kd e' - Kp e``, s = NaN.
    SMC (kind 1): g0 = gamma, g1 = -(eta + gamma), g2 = beta, g3 = eps, w = Phi:
    ``s = e' + gamma e``, ``e_ddot* = -(eta + gamma) e' - (beta |e| + eps) sw(s)`` with sw
    sign (1), saturation clip(s / Phi, -1, 1) (2) or tanh(s / Phi) (3).
    """
    if kind == 0:
        return -g1 * ed - g0 * e, 0.0 * e + np.nan
    s = ed + g0 * e
    if sw == 1:
        f = np.sign(s)
    elif sw == 2:
        f = np.minimum(np.maximum(s / w, -1.0), 1.0)
    else:
        f = np.tanh(s / w)
    return g1 * ed - (g2 * np.abs(e) + g3) * f, s


class _ComputedTorque:
    """Shared part of FL and SMC: e_ddot* -> x_ddot* -> S_dot* -> F = M~ S_dot* + V~."""

    name = ""
    _gains_type: type = object
    gains: Any

    def __init__(self, params: Params | Sequence[Params], gains: FLGains | SMCGains) -> None:
        if isinstance(params, Params):
            self._model = core.model(params)
        else:
            try:
                self._model = core.Model.stack(params)
            except TypeError:
                raise TypeError(
                    f"params must be a rps3_mj.Params or a sequence of them, got "
                    f"{type(params).__name__}"
                ) from None
        if not isinstance(gains, self._gains_type):
            raise TypeError(
                f"gains must be {self._gains_type.__name__}, got {type(gains).__name__}"
            )
        self.params = params
        self.gains = gains
        self._eta_gain: NDArray[np.float64] = np.asarray(getattr(gains, "eta", 0.0), dtype=float)

    def _set_law(self, kind: int, sw: int, rows: list[Any]) -> None:
        """Gains as one (G, 5, 3) array (G = 1, or the flattened per-run batch)."""
        rows = [np.asarray(r, dtype=float) for r in rows]
        gshape = np.broadcast_shapes(*(r.shape[:-1] for r in rows))
        G = np.stack([np.broadcast_to(r, gshape + (3,)) for r in rows], axis=-2)
        self._law = (kind, sw)
        self._gshape = gshape
        self._G = np.array(G.reshape(-1, 5, 3), order="C")

    def _error_acceleration(
        self, e: NDArray[np.float64], e_dot: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(e_ddot*, s)`` (..., 3) by the law in numpy (gains broadcast)."""
        G = self._G.reshape(self._gshape + (5, 3))
        kind, sw = self._law
        edd, s = _law(
            kind,
            sw,
            np.asarray(e, dtype=float),
            np.asarray(e_dot, dtype=float),
            G[..., 0, :],
            G[..., 1, :],
            G[..., 2, :],
            G[..., 3, :],
            G[..., 4, :],
        )
        return edd, s

    def kernel_args(self) -> tuple[int, int, NDArray[np.float64], core.Model]:
        """``(kind, sw, G, model)``: the law codes,
        the gains (n_g, 5, 3) (n_g = 1 or the flattened per-run batch) and the controller's
        :class:`rps3_mj.model.core.Model` (``model.kpar`` rows per parameter set)."""
        kind, sw = self._law
        return kind, sw, self._G, self._model

    def _law_rows(self) -> NDArray[np.float64]:
        """The gains rows (n_g, n) of the law (:meth:`law_function`), one per gain row of the
        batch: FL ``[Kp, Kd]`` (:func:`rps3_mj.control.law.fl_law`), SMC ``[gamma, eta, beta,
        eps, Phi, sw]`` (:func:`rps3_mj.control.law.smc_law`; eta as given: the law forms
        -(eta + gamma) as the numpy path does)."""
        kind, sw = self._law
        G = self._G
        n = G.shape[0]
        if kind == _FL:
            return np.concatenate([G[:, 0], G[:, 1]], axis=1)
        eta = np.broadcast_to(self._eta_gain, self._gshape + (3,)).reshape(-1, 3)
        cols = [G[:, 0], eta, G[:, 2], G[:, 3], G[:, 4]]
        return np.concatenate([*cols, np.full((n, 1), sw)], axis=1)

    def law_function(self) -> Callable[..., None]:
        """The law the compiled loops run: :func:`rps3_mj.control.law.fl_law` or
        :func:`rps3_mj.control.law.smc_law`."""
        return law.fl_law if self._law[0] == _FL else law.smc_law

    def law_spec(self) -> LawSpec:
        """The :class:`~rps3_mj.control.law.LawSpec` the compiled loops run: the law
        (:meth:`law_function`) with this controller's gains row (one parameter set and one
        gain row only: a batched controller has one row per run)."""
        rows = self._law_rows()
        one = rows.shape[0] == 1 and self._model.kpar.shape[0] == 1
        if not (one and isinstance(self.params, Params)):
            raise ValueError(f"{self.name}: a batched controller has no single law row")
        return LawSpec(self.law_function(), LawSpec.row(rows[0]), 0, self.name, self.params)

    def compute(self, t: float, state: TaskState, reference: ReferenceSample) -> ControlOutput:
        """Leg forces and internals at time t (s) for the measured state(s) and the reference.

        ``state.x``, ``state.xd`` (3,) or (..., 3); the reference's fields, the gains and the
        controller's parameter batch broadcast against them. The error law and then the model
        terms are each one vectorized evaluation: ``S_dot* = J_x x_ddot* + J_x_dot x_dot``,
        ``F = M~ S_dot* + V~`` (the physics core).
        """
        x = np.asarray(state.x, dtype=float)
        xd = np.asarray(state.xd, dtype=float)
        r = np.asarray(reference.x, dtype=float)
        rd = np.asarray(reference.xd, dtype=float)
        rdd = np.asarray(reference.xdd, dtype=float)
        gshape = self._gshape
        if x.ndim == xd.ndim == r.ndim == rd.ndim == rdd.ndim == 1 and not gshape:
            shape: tuple[int, ...] = ()
        else:
            shape = np.broadcast_shapes(
                x.shape[:-1], xd.shape[:-1], r.shape[:-1], rd.shape[:-1], rdd.shape[:-1], gshape
            )
        nb = math.prod(shape)
        if core.active_backend() == "numba":
            rows = self._law_rows()
            if gshape not in ((), shape):
                nr = rows.shape[1]
                rows = np.array(
                    np.broadcast_to(rows.reshape(gshape + (nr,)), shape + (nr,)).reshape(-1, nr),
                    order="C",
                )
            m = self._model
            par = (
                m.kpar
                if m.shape in ((), shape)
                else np.array(
                    np.broadcast_to(
                        m.par.reshape(m.shape + (-1,)), shape + m.par.shape[-1:]
                    ).reshape(-1, m.par.shape[-1]),
                    order="C",
                )
            )
            meas = np.full((nb, 4, 3), np.nan)
            meas[:, 0] = np.broadcast_to(x, shape + (3,)).reshape(-1, 3)
            meas[:, 1] = np.broadcast_to(xd, shape + (3,)).reshape(-1, 3)
            ref = np.stack(
                [np.broadcast_to(a, shape + (3,)).reshape(-1, 3) for a in (r, rd, rdd)], axis=1
            )
            lo = law.evaluate(
                self.law_function(), meas, ref, rows, par, flags=core.LEGS if m.has_legs else 0
            )
            out = np.empty((6, nb, 3))
            out[0] = meas[:, 0] - ref[:, 0]
            out[1] = meas[:, 1] - ref[:, 1]
            out[2], out[3], out[4], out[5] = lo[:, 1], lo[:, 2], lo[:, 3], lo[:, 0]
            if shape:
                e, e_dot, s, xdd_star, Sd, F = (out[k].reshape(shape + (3,)) for k in range(6))
            else:
                e, e_dot, s, xdd_star, Sd, F = (out[k, 0] for k in range(6))
            return ControlOutput(F=F, e=e, e_dot=e_dot, s=s, xdd_star=xdd_star, S_dot_star=Sd)
        e = x - r
        e_dot = xd - rd
        edd, s = self._error_acceleration(e, e_dot)
        xdd_star = rdd + edd
        e, e_dot, s, xdd_star = (
            np.broadcast_to(a, shape + (3,)).copy() for a in (e, e_dot, s, xdd_star)
        )
        d = core.fill(self._model, x, xd, task=True, accel=xdd_star, what=0)
        return ControlOutput(F=d.F, e=e, e_dot=e_dot, s=s, xdd_star=xdd_star, S_dot_star=d.S_dot)

    def __call__(
        self, t: float, state: TaskState, reference: ReferenceSample
    ) -> NDArray[np.float64]:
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
    gains: FLGains

    def __init__(self, params: Params, gains: FLGains) -> None:
        super().__init__(params, gains)
        self._set_law(_FL, 0, [gains.kp, gains.kd, np.zeros(3), np.zeros(3), np.ones(3)])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (name, gains, model params)."""
        return {
            "controller": self.name,
            "kp": _listed(self.gains.kp),
            "kd": _listed(self.gains.kd),
            "model_params": _params_dict(self.params),
        }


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
    gains: SMCGains

    def __init__(
        self, params: Params, gains: SMCGains, *, perturbation_bound: ArrayLike | None = None
    ) -> None:
        super().__init__(params, gains)
        self._gamma: NDArray[np.float64] = np.array(gains.gamma)
        self._eta = np.array(gains.eta)
        self._beta = np.array(gains.beta)
        self._eps = np.array(gains.eps)
        self._width = np.array(gains.boundary)
        self._set_law(
            _SMC,
            _SW_CODE[gains.switching.value],
            [self._gamma, -(self._eta + self._gamma), self._beta, self._eps, self._width],
        )
        if perturbation_bound is None:
            self.perturbation_bound = None
            self.margin = np.full(self._eps.shape, np.inf)
        else:
            fm = np.asarray(_triple(perturbation_bound, "perturbation_bound", positive=False))
            if np.any(fm < 0.0):
                raise ValueError(f"perturbation_bound must be >= 0, got {fm.tolist()}")
            eps, fmb = np.broadcast_arrays(self._eps, fm)
            bad = ~(eps > fmb)
            if np.any(bad):
                i = tuple(int(v) for v in np.argwhere(bad)[0])
                ax = _AXES[i[-1]] + (f" (run {list(i[:-1])})" if len(i) > 1 else "")
                raise ValueError(
                    f"SMC requires eps > f_m (eq. 44) on every axis: on {ax} eps = "
                    f"{float(eps[i]):g} <= f_m = {float(fmb[i]):g}; raise SMCGains.eps above "
                    f"the perturbation bound"
                )
            self.perturbation_bound = fm
            with np.errstate(divide="ignore"):
                self.margin = np.where(fm > 0.0, self._eps / np.maximum(fm, 1e-300), np.inf)

    def sliding_variable(self, e: ArrayLike, e_dot: ArrayLike) -> NDArray[np.float64]:
        """``s = e_dot + gamma e`` (eq. 41), (..., 3)."""
        s: NDArray[np.float64] = np.asarray(e_dot, dtype=float) + self._gamma * np.asarray(
            e, dtype=float
        )
        return s

    def reaching_time_bound(
        self, s0: ArrayLike, *, f_m: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Upper bound (3,) (s) on the time for ``|s|`` to fall from ``|s0|`` to the boundary layer.

        From ``d|s|/dt <= -eta |s| - c`` with ``c = eps - f_m`` (outside the layer every
        switching function used here is at least ``sw(Phi)``; for ``SIGN`` and
        ``SATURATION`` that is 1, for ``SIGMOID`` tanh(1), which scales c):
        ``t_r = ln((|s0| + c/eta) / (Phi + c/eta)) / eta`` (0 if already inside; for SIGN the
        target is s = 0).

        Args:
            s0: (..., 3) initial sliding variables.
            f_m: (..., 3) perturbation bound (default: the one given at construction, else 0).

        Returns:
            (..., 3) per axis (and run); all inf for a run where some axis has ``c <= 0``.
        """
        a0 = np.abs(np.asarray(s0, dtype=float))
        fm = (
            (self.perturbation_bound if self.perturbation_bound is not None else np.zeros(3))
            if f_m is None
            else np.asarray(f_m, dtype=float)
        )
        level = {Switching.SIGN: 1.0, Switching.SATURATION: 1.0, Switching.SIGMOID: math.tanh(1.0)}[
            self.gains.switching
        ]
        c = level * self._eps - fm
        target = np.zeros(3) if self.gains.switching is Switching.SIGN else self._width
        with np.errstate(divide="ignore", invalid="ignore"):
            r = c / self._eta
            t = np.where(a0 > target, np.log((a0 + r) / (target + r)) / self._eta, 0.0)
        # no finite bound for a run in which some axis has c <= 0
        return np.where(np.any(c <= 0.0, axis=-1, keepdims=True), np.inf, t)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (name, gains, perturbation bound and margin, model params)."""
        g = self.gains
        return {
            "controller": self.name,
            "gamma": _listed(g.gamma),
            "eta": _listed(g.eta),
            "beta": _listed(g.beta),
            "eps": _listed(g.eps),
            "boundary": _listed(g.boundary),
            "switching": g.switching.value,
            "perturbation_bound": (
                None if self.perturbation_bound is None else self.perturbation_bound.tolist()
            ),
            "eps_margin": np.asarray(self.margin, dtype=float).tolist(),
            "model_params": _params_dict(self.params),
        }


def law_group(c: Any) -> tuple[Any, ...] | None:
    """The key under which the runs' controllers are evaluated as ONE batched law (per-run
    models and gains stacked): ``("fl",)`` for exactly a :class:`FeedbackLinearization`,
    ``("smc", switching)`` for exactly a :class:`SlidingModeController`; None for any other
    object (a subclass may change ``compute``: it is evaluated on its own)."""
    if type(c) is FeedbackLinearization:
        return ("fl",)
    if type(c) is SlidingModeController:
        return ("smc", c.gains.switching)
    return None


def _params_dict(params: Params | Sequence[Params]) -> dict[str, Any] | list[Any]:
    if isinstance(params, Params):
        return params.to_dict()
    return [_params_dict(p) for p in params]


def matched_perturbation_bound(
    params: Params, x: ArrayLike, xd: ArrayLike, peak_force: ArrayLike
) -> NDArray[np.float64]:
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
    m = core.fill(core.model(params), X, XD, task=True, what=core.TASK)
    f = np.linalg.solve(m.Mx, (np.swapaxes(m.Jx, -1, -2) @ d)[..., None])[..., 0]
    out: NDArray[np.float64] = np.max(np.abs(f), axis=0, initial=0.0)
    return out
