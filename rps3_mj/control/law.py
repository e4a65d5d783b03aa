"""The control-law API: a law is ONE plain function that the compiled closed loop calls.

A law is written once, as a plain Python function that numba can compile, and runs inside the
compiled control period of both plants (analytic and MuJoCo), batched, with per-run gains::

    def law(meas, ref, gains, model, mem, out):
        ...

=========  ==========================================================================
argument   what it holds (SI units; x = (phi, theta, Zc), base frame, Euler x-y-z)
=========  ==========================================================================
``meas``   (4, 3) float64, read only: what the sensors give at the control instant:
           ``meas[0]`` x (rad, rad, m), ``meas[1]`` x' (rad/s, rad/s, m/s) (the pose
           sensor, noise included), ``meas[2]`` leg lengths l (m) and ``meas[3]`` leg
           rates S (m/s) (the leg encoders, quantised when an encoder resolution is set)
``ref``    (3, 3) float64, read only: x_r, x_r', x_r'' at the control instant
``gains``  (n,) float64, read only: this run's gains, in the law's own layout
``model``  a :class:`LawModel`: the CONTROLLER's model (its core parameter row, which
           may differ from the plant's), the control period ``dt`` (s) and scratch space
           for the model quantities below
``mem``    (m,) float64: this run's controller memory (integrators, filters), zero at
           t = 0, kept from one control period to the next; the law updates it in place
``out``    (4, 3) float64: ``out[0]`` the leg forces F (N), which the law must write;
           ``out[1]`` the sliding variable s, ``out[2]`` the commanded task acceleration
           x''*, ``out[3]`` the commanded leg acceleration S'* (recorded; NaN when the law
           does not write them)
=========  ==========================================================================

The law may call the model quantities of this module, which evaluate the physics core
(:mod:`rps3_mj.model.core`) for the controller's model at a task state: :func:`inverse_dynamics`
(``F = M~(q) S'* + V~(q, S)`` for a commanded x'', eq. 42), :func:`gravity_forces`
(``V~(q, 0)``), :func:`leg_lengths` (the inverse kinematics), :func:`leg_jacobian` (J_x = dl/dx),
:func:`mass_matrix` (M~) and :func:`bias_forces` (V~), and :func:`integrate_unless_saturated`
(conditional integration against ``model.force_limit``). The built-in laws use exactly these:
:func:`fl_law` and :func:`smc_law` here, ``fli_law`` and ``smc_i_law``
(:mod:`rps3_mj.control.integral_action`), ``pid_law`` (:mod:`rps3_mj.control.pid`) and
``sta_law`` (:mod:`rps3_mj.control.super_twisting`); there is no other door into the loop.
The loop is compiled once per law function (a run compiles only the laws it runs).
:class:`LawController` is the controller object of a built-in law; :func:`probe` calls a law
once before any run and says in one line what is wrong with it.

A :class:`LawSpec` (the law, the gains row per run, the memory size, a name) is what the
loop needs; ``law_spec()`` of :class:`rps3_mj.control.controllers.FeedbackLinearization` and the other
built-in controllers return theirs, and :class:`CompiledLaw` wraps a user's law as a
controller that every ``simulate`` entry point accepts.

Everything here is plain Python until compiled: the same functions run in the numpy path
(slowly, for tests and the general loop). Importing this module does not import numba.
"""

from __future__ import annotations

import inspect
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.model import core
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.model.params import Params

__all__ = [
    "LAW_OUTPUTS",
    "PROBE_POSE",
    "SMC_SATURATION",
    "SMC_SIGMOID",
    "SMC_SIGN",
    "CompiledLaw",
    "GainLike",
    "LawController",
    "LawGains",
    "LawModel",
    "LawSpec",
    "axis_gain",
    "bias_forces",
    "evaluate",
    "fl_law",
    "gravity_forces",
    "integrate_unless_saturated",
    "inverse_dynamics",
    "jit_modules",
    "law_model",
    "leg_jacobian",
    "leg_lengths",
    "mass_matrix",
    "probe",
    "register_jitables",
    "smc_law",
]

#: The rows of a law's ``out`` (4, 3): leg forces (N), sliding variable, x''*, S'*.
LAW_OUTPUTS = ("F", "s", "xdd_star", "S_dot_star")


class LawModel(NamedTuple):
    """The controller's model as a law sees it (numba reads the fields by name).

    Attributes:
        par: (1, P) the controller model's core parameter row (:attr:`core.Model.kpar`).
        flags: core flags (:data:`rps3_mj.model.core.LEGS` for legs with mass, else 0).
        dt: the control period (s): the time between two calls of the law.
        buf: (core.ROWS, 1) scratch column of the core.
        pos, vel, acc: (1, 3) scratch rows (x, x', x'').
        force_limit: the actuator limit (N) the loop applies after the law (inf: none); a
            law with integral action reads it for its anti-windup.
    """

    par: NDArray[np.float64]
    flags: int
    dt: float
    buf: NDArray[np.float64]
    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    acc: NDArray[np.float64]
    force_limit: float


def law_model(
    params: Params | NDArray[np.float64],
    dt: float,
    flags: int | None = None,
    force_limit: float = math.inf,
) -> LawModel:
    """The :class:`LawModel` of a controller model (``Params`` or a (1, P) core row), a
    control period ``dt`` (s) and the force limit (N; inf: none), with its own scratch."""
    if isinstance(params, Params):
        m = core.model(params)
        par = np.array(m.kpar, dtype=float, order="C")
        fl = core.LEGS if m.has_legs else 0
    else:
        par = np.array(params, dtype=float, order="C").reshape(1, -1)
        fl = 0
    return LawModel(
        par,
        fl if flags is None else int(flags),
        float(dt),
        np.zeros((core.ROWS, 1)),
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        float(force_limit),
    )


# --------------------------------------------------------------------------------------------
# model quantities (numba jitables; plain Python on the numpy path)
# --------------------------------------------------------------------------------------------
def _core_at(model, group):
    """The core at the task state loaded into ``model.pos`` / ``vel`` / ``acc`` (x, x',
    x''*) of the controller's model: its ``group`` of outputs (core.INVERSE or core.TASK)
    into ``model.buf``."""
    core.fill_kernel(
        model.par,
        0,
        model.pos,
        model.vel,
        model.acc,
        0,
        core.MODE_TASK,
        model.flags | group,
        model.buf,
        0,
    )


def inverse_dynamics(model, x, xd, xdd, F, S_dot):
    """The computed-torque forces of eq. (42) for a commanded task acceleration.

    At the task state (x, x') (rad, rad, m; rates) of the controller's model:
    ``S'* = J_x x''* + J_x' x'`` (m/s^2) into ``S_dot`` (3,) and ``F = M~(q) S'* + V~(q, S)``
    (N) into ``F`` (3,), for ``xdd`` = x''* (3,) (rad/s^2, rad/s^2, m/s^2)."""
    for c in range(3):
        model.pos[0, c] = x[c]
        model.vel[0, c] = xd[c]
        model.acc[0, c] = xdd[c]
    _core_at(model, core.INVERSE)
    for c in range(3):
        S_dot[c] = model.buf[core.O_SDD + c, 0]
        F[c] = model.buf[core.O_F + c, 0]


def gravity_forces(model, x, F):
    """The leg forces (N) that hold the platform (and legs with mass) at rest at x:
    ``V~(q, 0)`` (eq. 36 with S = 0, S' = 0) into ``F`` (3,)."""
    _task_terms_at(model, x)
    _core_at(model, core.INVERSE)
    for c in range(3):
        F[c] = model.buf[core.O_F + c, 0]


def _task_terms_at(model, x):
    for c in range(3):
        model.pos[0, c] = x[c]
        model.vel[0, c] = 0.0
        model.acc[0, c] = 0.0


def _task_terms(model, x, xd):
    _task_terms_at(model, x)
    for c in range(3):
        model.vel[0, c] = xd[c]
    _core_at(model, core.TASK)


def leg_lengths(model, x, l):
    """The inverse kinematics: leg lengths l (m) at the task pose x into ``l`` (3,)."""
    _task_terms(model, x, x)
    for c in range(3):
        l[c] = model.buf[core.O_L + c, 0]


def leg_jacobian(model, x, J):
    """J_x = dl/dx (3, 3) (m/rad, m/rad, 1) at the task pose x into ``J`` (row i: leg i)."""
    _task_terms(model, x, x)
    for i in range(3):
        for j in range(3):
            J[i, j] = model.buf[core.O_JX + 3 * i + j, 0]


def mass_matrix(model, x, M):
    """The reduced mass matrix M~(q) (3, 3) (kg) of eq. (36) at x into ``M``."""
    _task_terms(model, x, x)
    for i in range(3):
        for j in range(3):
            M[i, j] = model.buf[core.O_MT + 3 * i + j, 0]


def bias_forces(model, x, xd, V):
    """The reduced bias forces V~(q, S) (3,) (N) of eq. (36) at (x, x') into ``V``."""
    _task_terms(model, x, xd)
    for c in range(3):
        V[c] = model.buf[core.O_VT + c, 0]


def integrate_unless_saturated(model, F, mem, rate):
    """Conditional integration: ``mem[c] += rate[c] * model.dt`` (c = 0, 1, 2) unless some
    ``|F_i|`` exceeds ``model.force_limit`` (N): the anti-windup of the built-in laws with
    integral action (:mod:`rps3_mj.control.integral_action`, :mod:`rps3_mj.control.pid`)."""
    for i in range(3):
        if abs(F[i]) > model.force_limit:
            return
    for c in range(3):
        mem[c] += rate[c] * model.dt


# --------------------------------------------------------------------------------------------
# the built-in laws, written through the API above
# --------------------------------------------------------------------------------------------
def _computed_torque(model, meas, ref, xdd_err, out):
    """x''* = x_r'' + e''*, then F by :func:`inverse_dynamics` (out rows 0, 2, 3;
    ``xdd_err`` may be ``out[2]`` itself)."""
    xdd = out[2]
    for c in range(3):
        xdd[c] = ref[2, c] + xdd_err[c]
    inverse_dynamics(model, meas[0], meas[1], xdd, out[0], out[3])


def fl_law(meas, ref, gains, model, mem, out):
    """Feedback linearization (eq. 42): ``e''* = -Kd e' - Kp e`` per axis.

    Gains: ``[Kp (3) (1/s^2), Kd (3) (1/s)]``; no memory. ``out[1]`` (s) is NaN."""
    edd = out[2]  # e''* first, then x''* in place (no allocation per call)
    for c in range(3):
        e = meas[0, c] - ref[0, c]
        ed = meas[1, c] - ref[1, c]
        edd[c] = -gains[3 + c] * ed - gains[c] * e
        out[1, c] = math.nan
    _computed_torque(model, meas, ref, edd, out)


#: SMC switching codes in ``gains[15]``: sign, saturation (boundary layer), tanh.
SMC_SIGN, SMC_SATURATION, SMC_SIGMOID = 1, 2, 3


def smc_law(meas, ref, gains, model, mem, out):
    """The paper's sliding-mode law (eqs. 41-44, the loop of eq. 44 solved):
    ``s = e' + gamma e``, ``e''* = -(eta + gamma) e' - (beta |e| + eps) sw(s)``.

    Gains: ``[gamma (3) (1/s), eta (3) (1/s), beta (3) (1/s^2), eps (3) (rad/s^2 or m/s^2),
    Phi (3) (boundary-layer width, units of s), switching code]`` (:data:`SMC_SIGN`,
    :data:`SMC_SATURATION`, :data:`SMC_SIGMOID`); no memory."""
    edd = out[2]  # e''* first, then x''* in place (no allocation per call)
    sw = int(gains[15])
    for c in range(3):
        e = meas[0, c] - ref[0, c]
        ed = meas[1, c] - ref[1, c]
        g = gains[c]
        s = ed + g * e
        w = gains[12 + c]
        if sw == SMC_SIGN:
            f = np.sign(s)
        elif sw == SMC_SATURATION:
            f = min(max(s / w, -1.0), 1.0)
        else:
            f = math.tanh(s / w)
        edd[c] = -(gains[3 + c] + g) * ed - (gains[6 + c] * abs(e) + gains[9 + c]) * f
        out[1, c] = s
    _computed_torque(model, meas, ref, edd, out)


_JITABLE: list[Callable[..., Any]] = [
    _core_at,
    _task_terms_at,
    inverse_dynamics,
    gravity_forces,
    _task_terms,
    leg_lengths,
    leg_jacobian,
    mass_matrix,
    bias_forces,
    integrate_unless_saturated,
    _computed_torque,
    fl_law,
    smc_law,
]


def _jitables() -> list[Callable[..., Any]]:
    """Every function a compiled built-in law calls (and the laws), callees first."""
    return [*_JITABLE, *integral_action.JITABLE, *pid.JITABLE, *super_twisting.JITABLE]


def jit_modules() -> tuple[ModuleType, ...]:
    """The modules whose functions a compiled caller of a built-in law runs: the core,
    this module and the modules of the other built-in laws (the ``deps`` of
    :func:`rps3_mj.model.jit.compile_cached`, so that a change in any law recompiles)."""
    return (core, sys.modules[__name__], integral_action, pid, super_twisting)


def register_jitables() -> None:
    """Make the model quantities and the built-in laws callable from compiled code (imports
    numba; the core's kernel becomes its compiled dispatcher)."""
    from rps3_mj.model import jit

    core.register_jitables()
    # the small model-quantity helpers sit on every control period's path: typed once and
    # inlined by LLVM into the laws that call them (numba-IR inlining typed them again in
    # every law: 2x the compile time of the second law). The laws themselves are never
    # numba-inlined: inlining a law into the period's kernel (where it is a closure value)
    # gave NaN forces (tests/test_period.py runs law.smc_law as a user law to keep it so)
    laws = {fl_law, smc_law}
    jit.register([f for f in _JITABLE if f not in laws], llvm_inline=True)
    jit.register(_jitables())


# --------------------------------------------------------------------------------------------
# what the loop needs of a controller
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LawSpec:
    """A control law as the compiled loop runs it.

    Attributes:
        function: the law (module docstring), a plain function numba can compile.
        gains: (n,) this run's gains row (float64, read only).
        memory: the size m of the law's memory (0: stateless).
        name: the controller's name (metadata, messages).
        model: the controller's model parameters.
    """

    function: Callable[..., None]
    gains: NDArray[np.float64]
    memory: int
    name: str
    model: Params

    @staticmethod
    def row(values: ArrayLike) -> NDArray[np.float64]:
        """A gains row: a read-only, C-contiguous float64 copy of ``values`` (1-D)."""
        g = np.array(values, dtype=float, order="C").reshape(-1)
        g.setflags(write=False)
        return g


class CompiledLaw:
    """A user's law (module docstring) as a controller every ``simulate`` entry point accepts.

    In the compiled loop (both plants, pose sensor) the law runs compiled, per run; anywhere
    else (the general loop, ``compute`` called by hand) it runs as plain Python, one state at
    a time, with the leg measurement ``meas[2:]`` computed from the measured pose by the
    controller's model (there is no encoder there).

    Args:
        function: the law.
        params: the controller's model parameters.
        gains: the gains row (the law's own layout).
        memory: size of the law's memory (0: stateless).
        name: the controller's name (metadata; default the function's name).
        control_dt: the control period (s) the law is told in ``model.dt`` when evaluated
            outside the loop (the loop passes its own).
        force_limit: the actuator limit (N) the law is told in ``model.force_limit`` when
            evaluated outside the loop (inf: none; the loop passes its own).
    """

    def __init__(
        self,
        function: Callable[..., None],
        params: Params,
        gains: ArrayLike,
        *,
        memory: int = 0,
        name: str | None = None,
        control_dt: float = 1e-3,
        force_limit: float = math.inf,
    ) -> None:
        if not callable(function):
            raise TypeError(f"function must be a callable law, got {type(function).__name__}")
        if not isinstance(params, Params):
            raise TypeError(f"params must be a rps3_mj.Params, got {type(params).__name__}")
        if int(memory) != memory or memory < 0:
            raise ValueError(f"memory must be a whole number >= 0, got {memory!r}")
        self.function = function
        self.params = params
        self.gains = LawSpec.row(gains)
        self.memory = int(memory)
        self.name: str = name or str(getattr(function, "__name__", "law"))
        self.control_dt = float(control_dt)
        self.force_limit = float(force_limit)
        self._mem: NDArray[np.float64] | None = None
        probe(self.law_spec(), dt=self.control_dt, force_limit=self.force_limit)

    def law_spec(self) -> LawSpec:
        """The :class:`LawSpec` the compiled loop runs."""
        return LawSpec(self.function, self.gains, self.memory, self.name, self.params)

    def reset(self) -> None:
        """Forget the memory (the next ``compute`` starts from zeros)."""
        self._mem = None

    def compute(self, t: float, state: Any, reference: Any) -> Any:
        """The law at one state (3,) or a batch (B, 3) of states, in plain Python.

        Returns a :class:`rps3_mj.control.controllers.ControlOutput`-like object with F, s,
        xdd_star, S_dot_star (and e, e_dot)."""
        from rps3_mj.control.controllers import ControlOutput

        x = np.asarray(state.x, dtype=float)
        xd = np.asarray(state.xd, dtype=float)
        shape = np.broadcast_shapes(
            x.shape[:-1],
            xd.shape[:-1],
            np.shape(reference.x)[:-1],
            np.shape(reference.xd)[:-1],
            np.shape(reference.xdd)[:-1],
        )
        X = np.broadcast_to(x, shape + (3,)).reshape(-1, 3)
        XD = np.broadcast_to(xd, shape + (3,)).reshape(-1, 3)
        refs = [
            np.broadcast_to(np.asarray(a, dtype=float), shape + (3,)).reshape(-1, 3)
            for a in (reference.x, reference.xd, reference.xdd)
        ]
        n = X.shape[0]
        if self._mem is None or self._mem.shape[0] != n:
            self._mem = np.zeros((n, self.memory))
        model = law_model(self.params, self.control_dt, force_limit=self.force_limit)
        res = np.full((n, 4, 3), np.nan)
        meas = np.zeros((4, 3))
        ref = np.zeros((3, 3))
        J = np.zeros((3, 3))
        for i in range(n):
            meas[0], meas[1] = X[i], XD[i]
            leg_lengths(model, meas[0], meas[2])
            leg_jacobian(model, meas[0], J)
            meas[3] = J @ meas[1]
            for r in range(3):
                ref[r] = refs[r][i]
            self.function(meas, ref, self.gains, model, self._mem[i], res[i])
        F, s, xdd, Sd = (res[:, r].reshape(shape + (3,)) for r in range(4))
        e = X.reshape(shape + (3,)) - refs[0].reshape(shape + (3,))
        ed = XD.reshape(shape + (3,)) - refs[1].reshape(shape + (3,))
        return ControlOutput(F=F, e=e, e_dot=ed, s=s, xdd_star=xdd, S_dot_star=Sd)

    def __call__(self, t: float, state: Any, reference: Any) -> NDArray[np.float64]:
        """Leg forces F (N); see :meth:`compute`."""
        F: NDArray[np.float64] = self.compute(t, state, reference).F
        return F

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (name, law, gains, memory, model params)."""
        fn = self.function
        return {
            "controller": self.name,
            "law": f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', '?')}",
            "gains": self.gains.tolist(),
            "memory": self.memory,
            "model_params": self.params.to_dict(),
        }


# --------------------------------------------------------------------------------------------
# a law over a batch of states, outside the loop
# --------------------------------------------------------------------------------------------
def _evaluate_factory(digest, law):
    def evaluate(meas, ref, gains, par, flags, dt, force_limit, mem, out):
        """``law`` at each state i: gains row i (or 0), parameter row i (or 0), memory row i."""
        if digest == 0:
            return
        buf = np.empty((core.ROWS, 1))
        pos = np.zeros((1, 3))
        vel = np.zeros((1, 3))
        acc = np.zeros((1, 3))
        one_g = gains.shape[0] == 1
        one_p = par.shape[0] == 1
        for i in range(meas.shape[0]):
            gi = 0 if one_g else i
            pi = 0 if one_p else i
            model = LawModel(par[pi : pi + 1], flags, dt, buf, pos, vel, acc, force_limit)
            law(meas[i], ref[i], gains[gi], model, mem[i], out[i])

    return evaluate


_evaluators: dict[Any, Any] = {}


def evaluate(
    function: Callable[..., None],
    meas: NDArray[np.float64],
    ref: NDArray[np.float64],
    gains: NDArray[np.float64],
    par: NDArray[np.float64],
    *,
    flags: int = 0,
    dt: float = 1e-3,
    force_limit: float = math.inf,
    mem: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """A law at n states at once, outside the loop: ``meas`` (n, 4, 3), ``ref`` (n, 3, 3),
    gains rows (n or 1, n_g), controller-model core rows ``par`` (n or 1, P) with their
    ``flags``, memory (n, m) (updated in place; default zeros). Returns ``out`` (n, 4, 3)
    (module docstring; NaN where the law wrote nothing). Compiled on the numba backend of
    the core (once per law), plain Python otherwise."""
    n = meas.shape[0]
    out = np.full((n, 4, 3), np.nan)
    mem = np.zeros((n, 1)) if mem is None else mem
    args = (
        np.ascontiguousarray(meas, dtype=float),
        np.ascontiguousarray(ref, dtype=float),
        np.ascontiguousarray(gains, dtype=float),
        np.ascontiguousarray(par, dtype=float),
        int(flags),
        float(dt),
        float(force_limit),
        mem,
        out,
    )
    if core.active_backend() != "numba":
        _evaluate_factory(1, function)(*args)  # the same source, as plain Python
        return out
    fn = getattr(function, "py_func", function)
    kern = _evaluators.get(fn)
    if kern is None:
        from rps3_mj.model import jit

        register_jitables()
        jit.register([fn])
        deps = list(jit_modules())
        mod = inspect.getmodule(fn)
        if mod is not None and getattr(mod, "__file__", None) and mod not in deps:
            deps.append(mod)
        kern = _evaluators[fn] = jit.compile_cached(_evaluate_factory, tuple(deps), args=(fn,))
    kern(*args)
    return out


#: The task pose (rad, rad, m) at which :func:`probe` calls a law: level, at the home height.
PROBE_POSE = (0.0, 0.0, 0.5)


def probe(
    spec: LawSpec,
    params: Params | None = None,
    *,
    dt: float = 1e-3,
    force_limit: float = math.inf,
) -> None:
    """Call a law once, in plain Python, before any run: at rest at :data:`PROBE_POSE` with
    the reference there too (legs measured by the controller's model), the spec's gains and
    a zero memory. :class:`CompiledLaw` calls it when it is made.

    Args:
        spec: the law (its ``function``, ``gains``, ``memory`` and ``name``).
        params: the controller's model (default ``spec.model``).
        dt: the control period (s) in ``model.dt``; force_limit: ``model.force_limit`` (N).

    Raises:
        ValueError: one line naming the law and what is wrong: it does not take the six
            arguments ``(meas, ref, gains, model, mem, out)``, it raised (e.g. it reads a field
            of the model that does not exist, or writes a wrong shape), or the leg forces
            ``out[0]`` it left are not 3 finite numbers.
    """
    name = spec.name
    fn = getattr(spec.function, "py_func", spec.function)  # a numba dispatcher: its Python
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # a builtin or C function: no signature to read
        sig = None
    if sig is not None:
        try:
            sig.bind(*range(6))
        except TypeError:
            raise ValueError(
                f"law {name!r} must take the 6 arguments (meas, ref, gains, model, mem, out), "
                f"its signature is {sig}"
            ) from None
    model = law_model(spec.model if params is None else params, dt, force_limit=force_limit)
    x = np.array(PROBE_POSE)
    meas = np.zeros((4, 3))
    meas[0] = x
    leg_lengths(model, x, meas[2])
    ref = np.zeros((3, 3))
    ref[0] = x
    for a in (meas, ref):
        a.setflags(write=False)
    mem = np.zeros(spec.memory)
    out = np.full((4, 3), math.nan)
    try:
        with np.errstate(all="ignore"):
            fn(meas, ref, spec.gains, model, mem, out)
    except Exception as exc:  # noqa: BLE001 - any failure of user code: reported as one line
        what = " ".join(str(exc).split()) or "(no message)"
        raise ValueError(
            f"law {name!r} raised {type(exc).__name__} when probed at rest at the home pose "
            f"x = {list(PROBE_POSE)}: {what}"
        ) from None
    F = out[0]
    if not np.all(np.isfinite(F)):
        raise ValueError(
            f"law {name!r} returned leg forces out[0] = {F.tolist()} when probed at rest at the "
            f"home pose x = {list(PROBE_POSE)}: it must write 3 finite forces (N)"
        )
    # a built-in law is known to compile (tests/test_laws.py compiles each): only a user's
    # law is compiled here, ahead of its run (a built-in controller made in a new process
    # would otherwise compile or load an evaluator it never uses)
    if core.active_backend() == "numba" and fn not in _jitables():
        _probe_compiled(spec, model, meas, ref)


def _probe_compiled(spec: LawSpec, model: LawModel, meas: Any, ref: Any) -> None:
    """Compile the law (numba) through :func:`evaluate` at the probe state: a law that runs
    as Python but that numba cannot compile (a dict, a Python object, an unsupported call) is
    refused here, in one line naming it, instead of with numba's traceback once a run starts
    (the loop compiles the same function with the same argument types)."""
    from numba.core.errors import NumbaError

    try:
        evaluate(
            spec.function,
            np.array(meas)[None],
            np.array(ref)[None],
            spec.gains.reshape(1, -1),
            model.par,
            flags=model.flags,
            dt=model.dt,
            force_limit=model.force_limit,
            mem=np.zeros((1, max(1, spec.memory))),
        )
    except NumbaError as exc:
        text = str(exc).replace("\x1b[1m", "").replace("\x1b[0m", "")
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        # numba nests the errors of the callees: the innermost one names what it cannot do
        keys = ("Untyped global name", "Unknown attribute", "Cannot determine", "Invalid use")
        found = [ln for ln in lines if ln.startswith(keys)]
        first = found[-1] if found else (lines[0] if lines else type(exc).__name__)
        raise ValueError(
            f"law {spec.name!r} runs as Python but numba cannot compile it (the compiled loop "
            f"runs laws compiled): {first}"
        ) from None


# --------------------------------------------------------------------------------------------
# a built-in law as a controller object (the laws' modules below subclass it)
# --------------------------------------------------------------------------------------------
#: A per-axis (or per-leg) gain as given to a gains record: a scalar (broadcast) or 3 values.
GainLike = float | ArrayLike


def axis_gain(
    value: float | ArrayLike, name: str, *, positive: bool = True
) -> tuple[float, float, float]:
    """A per-axis (or per-leg) gain: 3 finite floats (a scalar is broadcast), each > 0 unless
    ``positive`` is False (then >= 0). ``name`` is used in the message."""
    a = np.broadcast_to(np.asarray(value, dtype=float), (3,)) if np.ndim(value) == 0 else None
    if a is None:
        a = np.asarray(value, dtype=float)
        if a.shape != (3,):
            raise ValueError(f"{name} must be a scalar or 3 values, got shape {a.shape}")
    ok = np.isfinite(a) & ((a > 0.0) if positive else (a >= 0.0))
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise ValueError(
            f"{name} must be finite and {'> 0' if positive else '>= 0'} on every axis, got "
            f"{a.tolist()} ({X_NAMES[k]}: {a[k]:g})"
        )
    return (float(a[0]), float(a[1]), float(a[2]))


class LawGains(Protocol):
    """What :class:`LawController` needs of a gains record."""

    def row(self) -> tuple[float, ...]:
        """The law's gains row (its own layout), without the code."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains (lists per axis)."""
        ...


class LawController:
    """A built-in law as a controller (subclasses set ``name``, ``function`` (the law),
    ``memory`` and ``gains_type``).

    Args:
        params: the controller's model parameters.
        gains: the law's gains record.
        control_dt: the control period (s) the law integrates its memory with on the plain-
            Python path (the compiled loop passes its own).
        force_limit: the actuator limit (N) the anti-windup of a law with integral action
            reads on that path (inf: none).

    The memory (integrators) starts from zero at t = 0: ``compute`` at ``t == 0`` forgets it,
    so one controller object can be simulated again (not two runs of one batch at once: give
    each run its own controller).
    """

    name: str = ""
    memory: ClassVar[int] = 0
    gains_type: ClassVar[type] = object

    @staticmethod
    def function(meas: Any, ref: Any, gains: Any, model: Any, mem: Any, out: Any) -> None:
        """The law (a subclass sets its own: ``function = staticmethod(its_law)``)."""
        raise NotImplementedError

    def __init__(
        self,
        params: Params,
        gains: Any,
        *,
        control_dt: float = 1e-3,
        force_limit: float | None = math.inf,
    ) -> None:
        if not isinstance(params, Params):
            raise TypeError(f"params must be a rps3_mj.Params, got {type(params).__name__}")
        if not isinstance(gains, self.gains_type):
            raise TypeError(f"gains must be {self.gains_type.__name__}, got {type(gains).__name__}")
        if not (math.isfinite(control_dt) and control_dt > 0.0):
            raise ValueError(f"control_dt must be > 0 s, got {control_dt!r}")
        self.params = params
        self.gains: Any = gains
        self.control_dt = float(control_dt)
        self.force_limit = math.inf if force_limit is None else float(force_limit)
        self._law = CompiledLaw(
            self.function,
            params,
            self.gains_row(),
            memory=self.memory,
            name=self.name,
            control_dt=self.control_dt,
            force_limit=self.force_limit,
        )

    def gains_row(self) -> NDArray[np.float64]:
        """The law's gains row (the layout of its ``function``)."""
        return LawSpec.row(self.gains.row())

    def law_spec(self) -> LawSpec:
        """The :class:`~rps3_mj.control.law.LawSpec` the compiled loop runs."""
        return LawSpec(self.function, self.gains_row(), self.memory, self.name, self.params)

    def reset(self) -> None:
        """Forget the memory (the next ``compute`` starts from zeros)."""
        self._law.reset()

    def compute(self, t: float, state: Any, reference: Any) -> Any:
        """The law at one state (3,) or a batch (B, 3), in plain Python (a
        :class:`rps3_mj.control.controllers.ControlOutput`); the memory advances by one
        control period per call and restarts at ``t == 0``."""
        if t == 0.0:
            self._law.reset()
        return self._law.compute(t, state, reference)

    def __call__(self, t: float, state: Any, reference: Any) -> NDArray[np.float64]:
        """Leg forces F (N); see :meth:`compute`."""
        F: NDArray[np.float64] = self.compute(t, state, reference).F
        return F

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (name, gains, memory, limits, model params)."""
        return {
            "controller": self.name,
            **self.gains.to_dict(),
            "law": self.function.__name__,
            "memory": self.memory,
            "control_dt_s": self.control_dt,
            "force_limit_N": self.force_limit if math.isfinite(self.force_limit) else None,
            "model_params": self.params.to_dict(),
        }


# The other built-in laws (their modules import the model quantities above from here).
from rps3_mj.control import integral_action, pid, super_twisting  # noqa: E402
