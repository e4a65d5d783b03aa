"""The physics core of the 3-RPS: one implementation of the kinematics and the reduced dynamics.

Model / data split (as Pinocchio's ``Model``/``Data`` or MuJoCo's ``mjModel``/``mjData``):

* :class:`Model` holds the constants, built once from one :class:`~rps3_mj.Params` or from a
  batch of them (leading dimensions, e.g. per-run controller-model parameters of a batched
  simulation): :func:`model` (cached for one ``Params``) or :meth:`Model.stack`.
* :func:`fill` evaluates every per-state quantity ONCE for a batch of states and returns a
  :class:`Data`: rotation T, E, E_b, rho_i = T b_i, B_i, L_i, l_i, n_i, the leg Jacobian W, the
  plane-constraint rows, the paper's constraint rows (eq. 15), dq/dx, J_x = dl/dx, N, N_dot S,
  the 6-D M and V, the reduced M~ and V~, J_x_dot x_dot, the task-space Mx and bx, and, given leg
  forces, the forward dynamics S' and x''. Two ways to give the state: a pose ``q`` with leg
  rates ``S`` (``task=False``), or the independent coordinates ``x = (phi, theta, Zc)`` with
  their rates ``x_dot`` (``task=True``; the dependent coordinates follow from eqs. 8-10).

Example::

    from rps3_mj.model import core
    d = core.fill(core.model(Params()), x, xd, task=True)          # x, xd: (..., 3)
    d.Mt, d.Vt, d.Jx, d.Jd_xd                                       # M~, V~, J_x, J_x' x'
    a = core.fill(core.model(p), x, xd, task=True, forces=F).xdd   # forward dynamics

The core does NO input validation (hot loops): ``rps3_mj.model.kinematics`` and
``rps3_mj.model.dynamics`` are the validated entry points over it. ``Data.res`` (plane residual),
``Data.den`` (cos phi + cos theta), ``Data.det_Jx`` and ``Data.cond_bound`` let them judge a
state without computing anything twice.

Implementation: ONE source, two execution modes. The per-state kernel ``_fill`` is written
in scalar style with tuples (``numba.extending.register_jitable``): compiled with numba
(``@njit(cache=True, nogil=True)``, a loop over the batch) it is the fast path; called as plain
Python with numpy arrays in place of the scalars it is the vectorized numpy path (``backend=
"numpy"``; the default when numba is missing or ``RPS3_BACKEND=numpy``). ``tests/test_core.py``
keeps the two equal. ``_fill`` runs named steps (``_pose``, ``_legs``, ``_jacobians``,
``_motion``, ``_task_terms``, ``_leg_terms``, ``_reduced``, then the ``_put_*`` writers of the
requested groups) that pass NamedTuple records; LLVM inlines them into the compiled kernel.
numba's cache is keyed on THIS file: kernel code called from here must live here. Compiled
code in OTHER modules that calls :data:`fill_kernel` (the compiled control law and closed
loops) is compiled with :func:`rps3_mj.model.jit.compile_cached`, whose cache key includes a
digest of this file, so it never runs stale machine code after a change here.

Extension point for legs with mass (issue 13): the reduced model is assembled in one place,
``_reduced``, in leg space (S coordinates): further leg-space terms (M_leg, V_leg) are added
there. What a leg model needs is in :class:`Data`: ``l, n, n_dot, Bd (B_i'), S, N, NdS, JB
(dB_i/dS), B_ddot0`` (B_i'' at x'' = 0) and ``g`` (gravity vector).

Units and frames: README "Conventions" (SI, radians, base frame, x-y-z Euler angles).
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import math
import os
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.model.params import Params

#: Kernel helpers, registered with numba (register_jitable, inlined by LLVM) when the kernel
#: is first compiled: importing this module does not import numba.
_JITABLE: list[Any] = []


def _jitable(fn: Any) -> Any:
    """Mark a kernel helper: plain Python (the numpy path) and callable from compiled code."""
    _JITABLE.append(fn)
    return fn


__all__ = [
    "ALL",
    "BACKENDS",
    "COND",
    "DIAG",
    "FORWARD",
    "INVERSE",
    "LACC",
    "LEGS",
    "MODE_POSE",
    "MODE_QD",
    "MODE_TASK",
    "POSE",
    "ROWS",
    "TASK",
    "Data",
    "Model",
    "active_backend",
    "backend",
    "body_rate_rows",
    "default_backend",
    "euler_rate_bias_terms",
    "euler_rate_rows",
    "fill",
    "fill_kernel",
    "model",
    "passes",
    "reduced_from_task",
    "register_jitables",
    "rotation_rows",
    "screened_forward",
]

#: cos/sin of the leg angles 0, 120, 240 deg, exactly np.cos/np.sin(np.deg2rad(...)), the values
#: of kinematics.LEG_ANGLES.
_CA = (1.0, -0.4999999999999998, -0.5000000000000004)
_SA = (0.0, 0.8660254037844387, -0.8660254037844384)

#: Parameter columns of Model.par: the platform's, then the legs' (``Params.legs``, zeros for
#: massless legs; the axial inertias never enter the dynamics, see rps3_mj.model.legs).
_PAR_FIELDS = ("R", "r", "m_p", "Ixx", "Iyy", "Izz", "g")
_LEG_FIELDS = (
    "cylinder_mass",
    "cylinder_com",
    "cylinder_inertia_transverse",
    "rod_mass",
    "rod_com",
    "rod_inertia_transverse",
)
_NPAR = len(_PAR_FIELDS) + len(_LEG_FIELDS)


def _par_row(p: Params) -> list[float]:
    """One row of Model.par for ``p``."""
    legs = [0.0] * len(_LEG_FIELDS) if p.legs is None else [getattr(p.legs, f) for f in _LEG_FIELDS]
    return [getattr(p, f) for f in _PAR_FIELDS] + legs


BACKENDS = ("numba", "numpy")


def default_backend() -> str:
    """``"numba"`` when numba is installed and ``RPS3_BACKEND`` is not ``"numpy"``."""
    if os.environ.get("RPS3_BACKEND", "").lower() == "numpy" or _override.get("name") == "numpy":
        return "numpy"
    if _override.get("name") == "numba" or importlib.util.find_spec("numba") is not None:
        return "numba"
    return "numpy"  # pragma: no cover - machines without numba


_override: dict[str, str] = {}


@contextlib.contextmanager
def backend(name: str):
    """Run every :func:`fill` inside the block with the given backend (``"numba"`` or
    ``"numpy"``), e.g. to test the numpy execution of the kernel or to inject a wrong formula
    into it (compiled code cannot be patched)."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    old = _override.get("name")
    _override["name"] = name
    _env_backend.cache_clear()
    try:
        yield
    finally:
        if old is None:
            _override.pop("name", None)
        else:
            _override["name"] = old
        _env_backend.cache_clear()


# --------------------------------------------------------------------------------------------
# model
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Model:
    """Constants of one parameter set or of a batch of them.

    Attributes:
        params: the ``Params`` (one) or a tuple of them (the batch flattened, C order).
        shape: batch shape of the parameter sets (``()`` for one).
        par: (P, 13) read-only array, columns R, r, m_p, Ixx, Iyy, Izz, g, then the legs'
            cylinder mass, centre-of-mass distance, transverse inertia, rod mass, centre-of-mass
            distance, transverse inertia (SI; zeros for massless legs); P = prod(shape).
        has_legs: some parameter set has legs with mass (``Params.legs``): the kernel then adds
            their terms (``_leg_terms``).
    """

    params: Any
    shape: tuple[int, ...]
    par: NDArray[np.float64]
    _kpar: NDArray[np.float64] = field(init=False, repr=False)
    has_legs: bool = field(init=False)

    def __post_init__(self) -> None:
        sets = (self.params,) if isinstance(self.params, Params) else (self.params or ())
        object.__setattr__(
            self, "has_legs", any(getattr(p, "legs", None) is not None for p in sets)
        )
        # the kernel gets a writable private copy (numba compiles read-only arrays separately)
        kpar = np.array(self.par, dtype=float, order="C").reshape(-1, _NPAR)
        view = kpar.view()
        view.setflags(write=False)
        object.__setattr__(self, "_kpar", kpar)
        object.__setattr__(self, "par", view)

    @property
    def kpar(self) -> NDArray[np.float64]:
        """The kernel's writable C-contiguous copy of :attr:`par` (for compiled callers of
        :func:`fill_kernel`; do not modify)."""
        return self._kpar

    @classmethod
    def stack(cls, params: Params | Sequence[Any]) -> Model:
        """A model of a batch of parameter sets (nested sequences of ``Params``)."""
        if isinstance(params, Params):
            return model(params)
        arr = _object_array(params)
        flat = arr.reshape(-1)
        for p in flat:
            if not isinstance(p, Params):
                raise TypeError(f"params must be rps3_mj.Params, got {type(p).__name__}")
        par = np.array([_par_row(p) for p in flat], dtype=float)
        return cls(params=tuple(flat), shape=arr.shape, par=par)


def _object_array(params: Any) -> NDArray[Any]:
    """Nested sequences of Params as an object array (Params itself is not a sequence)."""
    if isinstance(params, Params):
        out = np.empty((), dtype=object)
        out[()] = params
        return out
    if isinstance(params, np.ndarray) and params.dtype == object:
        return params
    items = [_object_array(p) for p in params]
    out = np.empty((len(items),) + (items[0].shape if items else ()), dtype=object)
    for k, it in enumerate(items):
        out[k, ...] = it
    return out


@functools.lru_cache(maxsize=256)
def model(params: Params) -> Model:
    """The (cached) model of one parameter set."""
    if not isinstance(params, Params):
        raise TypeError(f"params must be a rps3_mj.Params, got {type(params).__name__}")
    par = np.array([_par_row(params)], dtype=float)
    return Model(params=params, shape=(), par=par)


# --------------------------------------------------------------------------------------------
# output layout (rows of the struct-of-arrays buffer) and groups
# --------------------------------------------------------------------------------------------
#: Groups of Data fields that fill() writes (bit flags); DIAG is always written.
DIAG, COND, POSE, TASK, FORWARD, INVERSE, ALL, LACC = 1, 2, 4, 8, 16, 32, 64, 128
#: Internal flag: add the legs' terms (set by fill() when the model has legs with mass).
_LEGS = 256
_GROUP_NAMES = {
    DIAG: "DIAG",
    COND: "COND",
    POSE: "POSE",
    TASK: "TASK",
    FORWARD | INVERSE: "FORWARD or INVERSE",
    ALL: "ALL",
    LACC: "LACC",
}
#: Input modes: pose q + leg rates S; task x + x_dot; pose q + pose rates q_dot (6-D).
MODE_POSE, MODE_TASK, MODE_QD = 0, 1, 2

_FIELDS: list[tuple[str, tuple[int, ...], int]] = [
    ("res", (3,), DIAG),
    ("den", (), DIAG),
    ("det_Jx", (), DIAG),
    ("l", (3,), DIAG),
    ("cond_bound", (), COND | ALL),
    ("q", (6,), POSE),
    ("qd", (6,), POSE),
    ("x", (3,), POSE),
    ("xd", (3,), POSE),
    ("S", (3,), POSE),
    ("Jx", (3, 3), TASK),
    ("Jx_inv", (3, 3), TASK),
    ("Jd_xd", (3,), TASK),
    ("Mx", (3, 3), TASK),
    ("bx", (3,), TASK),
    ("Mt", (3, 3), TASK),
    ("Vt", (3,), TASK),
    ("S_dot", (3,), FORWARD | INVERSE),
    ("xdd", (3,), FORWARD | INVERSE),
    ("F", (3,), FORWARD | INVERSE),
    ("l_ddot", (3,), LACC),
    ("B_ddot", (3, 3), LACC),
    ("T", (3, 3), ALL),
    ("E", (3, 3), ALL),
    ("Eb", (3, 3), ALL),
    ("rho", (3, 3), ALL),
    ("B", (3, 3), ALL),
    ("L", (3, 3), ALL),
    ("n", (3, 3), ALL),
    ("Bd", (3, 3), ALL),
    ("n_dot", (3, 3), ALL),
    ("B_ddot0", (3, 3), ALL),
    ("B_ddot_S0", (3, 3), ALL),
    ("W", (3, 6), ALL),
    ("A_plane", (3, 6), ALL),
    ("A_paper", (3, 6), ALL),
    ("Q", (6, 3), ALL),
    ("N", (6, 3), ALL),
    ("NdS", (6,), ALL),
    ("qdd0", (6,), ALL),
    ("Mr", (3, 3), ALL),
    ("V", (6,), ALL),
    ("omega", (3,), ALL),
    ("omega_b", (3,), ALL),
]


def _layout() -> tuple[dict[str, tuple[int, int, tuple[int, ...], int]], int]:
    out, k = {}, 0
    for name, shape, group in _FIELDS:
        size = math.prod(shape)
        out[name] = (k, size, shape, group)
        k += size
    return out, k


_LAYOUT, _ROWS = _layout()
#: Rows of the struct-of-arrays buffer that :func:`fill_kernel` writes (``out[:, oi]``).
ROWS = _ROWS
#: Flag for :func:`fill_kernel`: add the legs' terms (the parameter set has legs with mass).
LEGS = _LEGS


def _o(name: str) -> int:
    return _LAYOUT[name][0]


# Row offsets as module constants (numba freezes globals at compile time).
O_RES, O_DEN, O_DET, O_L, O_COND = _o("res"), _o("den"), _o("det_Jx"), _o("l"), _o("cond_bound")
O_Q, O_QD, O_X, O_XD, O_S = _o("q"), _o("qd"), _o("x"), _o("xd"), _o("S")
O_JX, O_JXI, O_JD, O_MX, O_BX = _o("Jx"), _o("Jx_inv"), _o("Jd_xd"), _o("Mx"), _o("bx")
O_MT, O_VT, O_SDD, O_XDD, O_F, O_LDD = (
    _o("Mt"),
    _o("Vt"),
    _o("S_dot"),
    _o("xdd"),
    _o("F"),
    _o("l_ddot"),
)
O_T, O_E, O_EB, O_RHO, O_B, O_LV = _o("T"), _o("E"), _o("Eb"), _o("rho"), _o("B"), _o("L")
O_N3, O_BD, O_NDOT, O_BDD0, O_BDDS = (
    _o("n"),
    _o("Bd"),
    _o("n_dot"),
    _o("B_ddot0"),
    _o("B_ddot_S0"),
)
O_BDDL = _o("B_ddot")
O_W, O_AP, O_AC, O_QQ, O_NN = _o("W"), _o("A_plane"), _o("A_paper"), _o("Q"), _o("N")
O_NDS, O_QDD0, O_MR, O_V, O_W3, O_WB = (
    _o("NdS"),
    _o("qdd0"),
    _o("Mr"),
    _o("V"),
    _o("omega"),
    _o("omega_b"),
)


# --------------------------------------------------------------------------------------------
# small tuple algebra (scalars or numpy arrays alike); matrices are tuples of rows
# --------------------------------------------------------------------------------------------
@_jitable
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@_jitable
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@_jitable
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@_jitable
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@_jitable
def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@_jitable
def _mv(M, v):
    """M v."""
    return (_dot(M[0], v), _dot(M[1], v), _dot(M[2], v))


@_jitable
def _mtv(M, v):
    """M^T v."""
    return (
        M[0][0] * v[0] + M[1][0] * v[1] + M[2][0] * v[2],
        M[0][1] * v[0] + M[1][1] * v[1] + M[2][1] * v[2],
        M[0][2] * v[0] + M[1][2] * v[1] + M[2][2] * v[2],
    )


@_jitable
def _tr(M):
    return ((M[0][0], M[1][0], M[2][0]), (M[0][1], M[1][1], M[2][1]), (M[0][2], M[1][2], M[2][2]))


@_jitable
def _mm(A, B):
    """A B."""
    return (_mtv(B, A[0]), _mtv(B, A[1]), _mtv(B, A[2]))


@_jitable
def _inv3(A):
    """(inverse, determinant) of a 3x3 matrix by cofactors."""
    a, b, c = A[0]
    d, e, f = A[1]
    g, h, i = A[2]
    c0 = e * i - f * h
    c1 = f * g - d * i
    c2 = d * h - e * g
    det = a * c0 + b * c1 + c * c2
    k = 1.0 / det
    return (
        (
            (c0 * k, (c * h - b * i) * k, (b * f - c * e) * k),
            (c1 * k, (a * i - c * g) * k, (c * d - a * f) * k),
            (c2 * k, (b * g - a * h) * k, (a * e - b * d) * k),
        ),
        det,
    )


@_jitable
def _leg_acceleration(n, l, Bd, Bdd):
    """l'' = B'' . n + B' . n' with n' = (B' - (B' . n) n) / l (eqs. 16-18 corrected)."""
    s = _dot(n, Bd)
    return _dot(n, Bdd) + (_dot(Bd, Bd) - s * s) / l


@_jitable
def _ball_accelerations(Cdd, alpha, rho, ww):
    """B_i'' = C'' + alpha x rho_i + w x (w x rho_i) of the three legs (m/s^2, base frame), with
    the angular acceleration alpha and ``ww_i = w x (w x rho_i)``."""
    return (
        _add(Cdd, _add(_cross(alpha, rho[0]), ww[0])),
        _add(Cdd, _add(_cross(alpha, rho[1]), ww[1])),
        _add(Cdd, _add(_cross(alpha, rho[2]), ww[2])),
    )


@_jitable
def _put(out, k, oi, v):
    for j in range(len(v)):
        out[k + j, oi] = v[j]


@_jitable
def _put33(out, k, oi, M):
    _put(out, k, oi, M[0])
    _put(out, k + 3, oi, M[1])
    _put(out, k + 6, oi, M[2])


# --------------------------------------------------------------------------------------------
# rotations: the one implementation (kinematics.rotation & co. call these). Scalars or
# arrays alike; matrices returned as tuples of rows.
# --------------------------------------------------------------------------------------------
@_jitable
def rotation_rows(cf, sf, ct, st, cp, sp):
    """T = Rx(phi) Ry(theta) Rz(psi) (eq. 1), body -> base."""
    return (
        (ct * cp, -ct * sp, st),
        (cf * sp + sf * st * cp, cf * cp - sf * st * sp, -sf * ct),
        (sf * sp - cf * st * cp, sf * cp + cf * st * sp, cf * ct),
    )


@_jitable
def euler_rate_rows(cf, sf, ct, st):
    """E of eq. (2): omega = E eul' (base frame)."""
    z = 0.0 * cf
    return ((1.0 + z, z, st), (z, cf, -sf * ct), (z, sf, cf * ct))


@_jitable
def body_rate_rows(ct, st, cp, sp):
    """E_b = T^T E: omega_b = E_b eul' (body frame)."""
    z = 0.0 * ct
    return ((ct * cp, sp, z), (-ct * sp, cp, z), (st, z, 1.0 + z))


@_jitable
def euler_rate_bias_terms(cf, sf, ct, st, fd, td, pd):
    """E_dot eul' (eq. 3): alpha = E eul'' + E_dot eul'."""
    return (
        td * pd * ct,
        -fd * td * sf - fd * pd * cf * ct + td * pd * sf * st,
        fd * td * cf - fd * pd * sf * ct - td * pd * cf * st,
    )


# --------------------------------------------------------------------------------------------
# the kernel
# --------------------------------------------------------------------------------------------
@_jitable
def _reduced(Mx, bx, Jxi, Jd):
    """The reduced model of eq. (36) in leg space from the task-space terms:
    ``M~ = J_x^-T Mx J_x^-1`` (symmetrized), ``V~ = J_x^-T bx - M~ J_x_dot x_dot``.

    THE place where further leg-space terms (legs with mass, issue 13) are added.
    """
    Mt0 = _mm(_tr(Jxi), _mm(Mx, Jxi))
    m01 = 0.5 * (Mt0[0][1] + Mt0[1][0])
    m02 = 0.5 * (Mt0[0][2] + Mt0[2][0])
    m12 = 0.5 * (Mt0[1][2] + Mt0[2][1])
    Mt = ((Mt0[0][0], m01, m02), (m01, Mt0[1][1], m12), (m02, m12, Mt0[2][2]))
    Vt = _sub(_mtv(Jxi, bx), _mv(Mt, Jd))
    return Mt, Vt


class _Pose(NamedTuple):
    """A pose and what depends on it alone (one state, or arrays of states on the numpy path).

    ``C = (Xc, Yc, Zc)`` the platform centre (m, base frame); ``eul = (phi, theta, psi)``
    (rad, x-y-z Euler angles); ``trig = (cos phi, sin phi, cos theta, sin theta, cos psi,
    sin psi)``; ``T`` the rotation (body -> base), ``E`` (omega = E eul', base frame) and
    ``Eb`` (omega_b = E_b eul', body frame) as tuples of rows; ``zero`` a 0 of the state's
    type (``0.0 * Zc``: an array on the numpy path).
    """

    C: Any
    eul: Any
    trig: Any
    T: Any
    E: Any
    Eb: Any
    zero: Any


class _Legs(NamedTuple):
    """The legs at a pose, tuples over the legs i = 1, 2, 3 (base frame, m).

    ``rho_i = T b_i``, the ball joints ``B_i = C + rho_i``, ``L_i = B_i - P_i``, the lengths
    ``l_i = |L_i|``, the unit vectors ``n_i = L_i / l_i``, the revolute axes ``u_i`` (normals
    of the legs' planes) and the plane residuals ``res_i = u_i . B_i``.
    """

    rho: Any
    B: Any
    L: Any
    l: Any
    n: Any
    u: Any
    res: Any


class _Jacobians(NamedTuple):
    """The velocity maps at a pose, columns split into y = (Xc, Yc, psi) and x = (phi, theta,
    Zc) (m for lengths, rad for angles).

    Per leg: ``we_i = E^T (rho_i x n_i)`` and ``ae_i = E^T (rho_i x u_i)``, the angle columns of
    the rows of W = dl/dq and of the plane constraints; ``Wy``, ``Wx`` the y and x columns of
    W; ``Ayi`` the inverse of the plane constraints' y columns; ``Qy = dy/dx``; ``Jx = dl/dx``,
    ``Jxi`` its inverse, ``detJ`` its determinant.
    """

    we: Any
    ae: Any
    Wy: Any
    Wx: Any
    Ayi: Any
    Qy: Any
    Jx: Any
    Jxi: Any
    detJ: Any


class _Motion(NamedTuple):
    """The velocities at a state and the velocity-product accelerations (base frame, SI).

    ``xd = x'``, ``yd = y' = (Xc', Yc', psi')``, ``S = l'`` as the mode gives or implies it
    (m/s); ``w``, ``wb`` the angular velocity in the base and the body frame (rad/s); ``a0 =
    E_dot eul'`` (rad/s^2); per leg ``Bd_i = B_i'`` (m/s), ``ww_i = w x (w x rho_i)``,
    ``Bdd0_i = B_i''`` at x'' = 0 (m/s^2) and ``Sb_i = n_i . B_i'`` (m/s); ``cy = (Xc'', Yc'',
    psi'')`` at x'' = 0; ``Jd = J_x_dot x_dot`` (m/s^2).
    """

    xd: Any
    yd: Any
    S: Any
    w: Any
    wb: Any
    a0: Any
    Bd: Any
    ww: Any
    Bdd0: Any
    Sb: Any
    cy: Any
    Jd: Any


@_jitable
def _pose(r, pos, si, mode):
    """The :class:`_Pose` of state ``si``: q = pos[si] (6), or with MODE_TASK x = pos[si] (3)
    and the dependent coordinates of eqs. (8)-(10) (platform radius ``r``, m)."""
    if mode == MODE_TASK:
        phi = pos[si, 0]
        th = pos[si, 1]
        Zc = pos[si, 2]
        cf = np.cos(phi)
        sf = np.sin(phi)
        ct = np.cos(th)
        st = np.sin(th)
        psi = np.arctan2(-sf * st, cf + ct)
        cp = np.cos(psi)
        sp = np.sin(psi)
        T = rotation_rows(cf, sf, ct, st, cp, sp)
        Xc = 0.5 * r * (T[0][0] - T[1][1])
        Yc = -r * T[1][0]
    else:
        Xc = pos[si, 0]
        Yc = pos[si, 1]
        Zc = pos[si, 2]
        phi = pos[si, 3]
        th = pos[si, 4]
        psi = pos[si, 5]
        cf = np.cos(phi)
        sf = np.sin(phi)
        ct = np.cos(th)
        st = np.sin(th)
        cp = np.cos(psi)
        sp = np.sin(psi)
        T = rotation_rows(cf, sf, ct, st, cp, sp)
    E = euler_rate_rows(cf, sf, ct, st)
    Eb = body_rate_rows(ct, st, cp, sp)
    trig = (cf, sf, ct, st, cp, sp)
    return _Pose((Xc, Yc, Zc), (phi, th, psi), trig, T, E, Eb, 0.0 * Zc)


@_jitable
def _legs(R, r, pose):
    """The :class:`_Legs` at ``pose`` (base radius ``R``, platform radius ``r``, m)."""
    T = pose.T
    z0 = pose.zero
    rho0 = _scale(r, (T[0][0], T[1][0], T[2][0]))
    rho1 = _scale(
        r,
        (
            _CA[1] * T[0][0] + _SA[1] * T[0][1],
            _CA[1] * T[1][0] + _SA[1] * T[1][1],
            _CA[1] * T[2][0] + _SA[1] * T[2][1],
        ),
    )
    rho2 = _scale(
        r,
        (
            _CA[2] * T[0][0] + _SA[2] * T[0][1],
            _CA[2] * T[1][0] + _SA[2] * T[1][1],
            _CA[2] * T[2][0] + _SA[2] * T[2][1],
        ),
    )
    B0 = _add(pose.C, rho0)
    B1 = _add(pose.C, rho1)
    B2 = _add(pose.C, rho2)
    Lv = (
        (B0[0] - R * _CA[0], B0[1] - R * _SA[0], B0[2]),
        (B1[0] - R * _CA[1], B1[1] - R * _SA[1], B1[2]),
        (B2[0] - R * _CA[2], B2[1] - R * _SA[2], B2[2]),
    )
    l = (np.sqrt(_dot(Lv[0], Lv[0])), np.sqrt(_dot(Lv[1], Lv[1])), np.sqrt(_dot(Lv[2], Lv[2])))
    n = (_scale(1.0 / l[0], Lv[0]), _scale(1.0 / l[1], Lv[1]), _scale(1.0 / l[2], Lv[2]))
    u = (
        (-_SA[0] + z0, _CA[0] + z0, z0),
        (-_SA[1] + z0, _CA[1] + z0, z0),
        (-_SA[2] + z0, _CA[2] + z0, z0),
    )
    res = (_dot(u[0], B0), _dot(u[1], B1), _dot(u[2], B2))
    return _Legs((rho0, rho1, rho2), (B0, B1, B2), Lv, l, n, u, res)


@_jitable
def _jacobians(pose, legs):
    """The :class:`_Jacobians` at ``pose``: W = dl/dq (eq. 14, Euler-angle rates), the plane
    constraints' rows, dq/dx by eliminating y with the constraints, and J_x = dl/dx."""
    E = pose.E
    rho = legs.rho
    n = legs.n
    u = legs.u
    z0 = pose.zero
    we = (
        _mtv(E, _cross(rho[0], n[0])),
        _mtv(E, _cross(rho[1], n[1])),
        _mtv(E, _cross(rho[2], n[2])),
    )
    ae = (
        _mtv(E, _cross(rho[0], u[0])),
        _mtv(E, _cross(rho[1], u[1])),
        _mtv(E, _cross(rho[2], u[2])),
    )
    Ay = ((u[0][0], u[0][1], ae[0][2]), (u[1][0], u[1][1], ae[1][2]), (u[2][0], u[2][1], ae[2][2]))
    Ax = ((ae[0][0], ae[0][1], z0), (ae[1][0], ae[1][1], z0), (ae[2][0], ae[2][1], z0))
    Wy = ((n[0][0], n[0][1], we[0][2]), (n[1][0], n[1][1], we[1][2]), (n[2][0], n[2][1], we[2][2]))
    Wx = (
        (we[0][0], we[0][1], n[0][2]),
        (we[1][0], we[1][1], n[1][2]),
        (we[2][0], we[2][1], n[2][2]),
    )
    Ayi, _ = _inv3(Ay)
    AyiAx = _mm(Ayi, Ax)
    Qy = (_scale(-1.0, AyiAx[0]), _scale(-1.0, AyiAx[1]), _scale(-1.0, AyiAx[2]))  # dy/dx
    WyQ = _mm(Wy, Qy)
    Jx = (_add(Wx[0], WyQ[0]), _add(Wx[1], WyQ[1]), _add(Wx[2], WyQ[2]))  # J_x = dl/dx
    Jxi, detJ = _inv3(Jx)
    return _Jacobians(we, ae, Wy, Wx, Ayi, Qy, Jx, Jxi, detJ)


@_jitable
def _pose_maps(Qy, z0):
    """(dC/dx, d eul/dx), the rows of Q = dq/dx, from dy/dx (``z0`` a 0 of the state's type)."""
    one = 1.0 + z0
    return (Qy[0], Qy[1], (z0, z0, one)), ((one, z0, z0), (z0, one, z0), Qy[2])


@_jitable
def _rates(vel, si, mode, jac):
    """(x', y', l') of state ``si`` from ``vel[si]``: x' (MODE_TASK), l' = S (MODE_POSE) or
    q' (MODE_QD, taken as given; l' = W q' then)."""
    if mode == MODE_TASK:
        xd = (vel[si, 0], vel[si, 1], vel[si, 2])
        S = _mv(jac.Jx, xd)
        yd = _mv(jac.Qy, xd)
    elif mode == MODE_POSE:
        S = (vel[si, 0], vel[si, 1], vel[si, 2])
        xd = _mv(jac.Jxi, S)
        yd = _mv(jac.Qy, xd)
    else:
        xd = (vel[si, 3], vel[si, 4], vel[si, 2])
        yd = (vel[si, 0], vel[si, 1], vel[si, 5])
        S = _add(_mv(jac.Wy, yd), _mv(jac.Wx, xd))
    return xd, yd, S


@_jitable
def _motion(vel, si, mode, pose, legs, jac):
    """The :class:`_Motion` of state ``si``: the rates, the ball joints' velocities and their
    accelerations at x'' = 0 (the constraints' y'' solved for, eqs. 16-18 corrected)."""
    E = pose.E
    rho = legs.rho
    n = legs.n
    l = legs.l
    u = legs.u
    xd, yd, S = _rates(vel, si, mode, jac)
    eul_d = (xd[0], xd[1], yd[2])
    Cd = (yd[0], yd[1], xd[2])
    w = _mv(E, eul_d)
    wb = _mv(pose.Eb, eul_d)
    cf, sf, ct, st, _, _ = pose.trig
    a0 = euler_rate_bias_terms(cf, sf, ct, st, xd[0], xd[1], yd[2])
    wr = (_cross(w, rho[0]), _cross(w, rho[1]), _cross(w, rho[2]))
    Bd = (_add(Cd, wr[0]), _add(Cd, wr[1]), _add(Cd, wr[2]))
    ww = (_cross(w, wr[0]), _cross(w, wr[1]), _cross(w, wr[2]))
    acc0 = (
        _add(_cross(a0, rho[0]), ww[0]),
        _add(_cross(a0, rho[1]), ww[1]),
        _add(_cross(a0, rho[2]), ww[2]),
    )
    bA = (_dot(u[0], acc0[0]), _dot(u[1], acc0[1]), _dot(u[2], acc0[2]))
    cy0 = _mv(jac.Ayi, bA)
    cy = (-cy0[0], -cy0[1], -cy0[2])  # (Xc'', Yc'', psi'') at x'' = 0
    alpha0 = (a0[0] + E[0][2] * cy[2], a0[1] + E[1][2] * cy[2], a0[2] + E[2][2] * cy[2])
    Bdd0 = _ball_accelerations((cy[0], cy[1], pose.zero), alpha0, rho, ww)
    Sb = (_dot(n[0], Bd[0]), _dot(n[1], Bd[1]), _dot(n[2], Bd[2]))
    # J_x_dot x_dot = l'' at x'' = 0 = B'' . n + (|B'|^2 - (B' . n)^2) / l (eqs. 16-18 fixed)
    Jd = (
        _leg_acceleration(n[0], l[0], Bd[0], Bdd0[0]),
        _leg_acceleration(n[1], l[1], Bd[1], Bdd0[1]),
        _leg_acceleration(n[2], l[2], Bd[2], Bdd0[2]),
    )
    return _Motion(xd, yd, S, w, wb, a0, Bd, ww, Bdd0, Sb, cy, Jd)


@_jitable
def _task_terms(par, pi, T, Eb, z0, Qy, a0, wb, cy):
    """The platform's task-space model ``Mx x'' + bx = J_x^T F`` (massless legs), with
    M = blockdiag(m_p I, E_b^T I E_b), V = [m_p g e_z, E_b^T (I E_b' eul' + w_b x I w_b)]:
    ``Mx = Q^T M Q``, ``bx = Q^T (M q''(x'' = 0) + V)`` (Q = dq/dx). Also ``tau0 = I E_b' eul' +
    w_b x I w_b`` (N m, body frame), the rotational part of V being ``E_b^T tau0``."""
    mp = par[pi, 2]
    Iv = (par[pi, 3], par[pi, 4], par[pi, 5])
    g = par[pi, 6]
    Qt, Qr = _pose_maps(Qy, z0)
    EbQ = _mm(Eb, Qr)  # omega_b = EbQ x_dot
    QtT = _tr(Qt)
    EbQT = _tr(EbQ)
    IEbQT = (
        (Iv[0] * EbQ[0][0], Iv[1] * EbQ[1][0], Iv[2] * EbQ[2][0]),
        (Iv[0] * EbQ[0][1], Iv[1] * EbQ[1][1], Iv[2] * EbQ[2][1]),
        (Iv[0] * EbQ[0][2], Iv[1] * EbQ[1][2], Iv[2] * EbQ[2][2]),
    )
    Mx = (
        (
            mp * _dot(QtT[0], QtT[0]) + _dot(EbQT[0], IEbQT[0]),
            mp * _dot(QtT[0], QtT[1]) + _dot(EbQT[0], IEbQT[1]),
            mp * _dot(QtT[0], QtT[2]) + _dot(EbQT[0], IEbQT[2]),
        ),
        (
            mp * _dot(QtT[1], QtT[0]) + _dot(EbQT[1], IEbQT[0]),
            mp * _dot(QtT[1], QtT[1]) + _dot(EbQT[1], IEbQT[1]),
            mp * _dot(QtT[1], QtT[2]) + _dot(EbQT[1], IEbQT[2]),
        ),
        (
            mp * _dot(QtT[2], QtT[0]) + _dot(EbQT[2], IEbQT[0]),
            mp * _dot(QtT[2], QtT[1]) + _dot(EbQT[2], IEbQT[1]),
            mp * _dot(QtT[2], QtT[2]) + _dot(EbQT[2], IEbQT[2]),
        ),
    )
    ab0 = _mtv(T, a0)  # Eb_dot eul' = T^T (E_dot eul')
    Iwb = (Iv[0] * wb[0], Iv[1] * wb[1], Iv[2] * wb[2])
    cw = _cross(wb, Iwb)
    Ebc = (Eb[0][2] * cy[2], Eb[1][2] * cy[2], Eb[2][2] * cy[2])
    tau = (
        Iv[0] * (ab0[0] + Ebc[0]) + cw[0],
        Iv[1] * (ab0[1] + Ebc[1]) + cw[1],
        Iv[2] * (ab0[2] + Ebc[2]) + cw[2],
    )
    ft = (mp * cy[0], mp * cy[1], mp * g)
    bx = _add(_mv(QtT, ft), _mv(EbQT, tau))
    tau0 = (Iv[0] * ab0[0] + cw[0], Iv[1] * ab0[1] + cw[1], Iv[2] * ab0[2] + cw[2])
    return Mx, bx, tau0


def _fill(par, pi, pos, vel, frc, si, mode, flags, out, oi):
    """Every per-state quantity of state ``si`` with parameters ``pi``, written to ``out[:, oi]``.

    mode MODE_POSE: pos = q (6), vel = S (3); MODE_TASK: pos = x (3), vel = x_dot (3);
    MODE_QD: pos = q, vel = q_dot (6, need not be tangent to the manifold). frc: leg forces F
    (FORWARD), commanded accelerations (INVERSE: x'' in MODE_TASK, S' otherwise) or q'' (LACC).
    The steps: pose, legs, velocity maps, motion, the platform's task-space model (plus the
    legs' terms), the reduced model; then the requested groups are written.
    """
    pose = _pose(par[pi, 1], pos, si, mode)
    legs = _legs(par[pi, 0], par[pi, 1], pose)
    jac = _jacobians(pose, legs)
    mot = _motion(vel, si, mode, pose, legs, jac)
    Mx, bx, tau0 = _task_terms(par, pi, pose.T, pose.Eb, pose.zero, jac.Qy, mot.a0, mot.wb, mot.cy)
    if flags & _LEGS:
        Mx, bx = _leg_terms(par, pi, Mx, bx, pose, legs, jac, mot)
    Mt, Vt = _reduced(Mx, bx, jac.Jxi, mot.Jd)

    _put(out, O_RES, oi, legs.res)
    out[O_DEN, oi] = pose.trig[0] + pose.trig[2]
    out[O_DET, oi] = jac.detJ
    _put(out, O_L, oi, legs.l)
    if flags & POSE:
        S = mot.Sb if mode == MODE_QD else mot.S
        _put_pose(out, oi, pose.C, pose.eul, mot.xd, mot.yd, S)
    if flags & TASK:
        _put_task(out, oi, jac.Jx, jac.Jxi, mot.Jd, Mx, bx, Mt, Vt)
    if flags & FORWARD:
        _put_forward(out, oi, frc, si, jac.Jxi, mot.Jd, Mt, Vt)
    elif flags & INVERSE:
        _put_inverse(out, oi, frc, si, mode, jac.Jx, jac.Jxi, mot.Jd, Mt, Vt)
    if flags & LACC:
        # leg accelerations for a given q'' (6): B'' = C'' + alpha x rho + w x (w x rho)
        alpha = _add(_mv(pose.E, (frc[si, 3], frc[si, 4], frc[si, 5])), mot.a0)
        Bdd = _ball_accelerations((frc[si, 0], frc[si, 1], frc[si, 2]), alpha, legs.rho, mot.ww)
        _put_leg_accelerations(out, oi, legs.n, legs.l, mot.Bd, Bdd)
    if flags & (COND | ALL):
        cb, Npx, Npy = _paper_inverse(par[pi, 1], pose.trig, jac.we, jac.Wy, jac.Wx)
        out[O_COND, oi] = cb
        if flags & ALL:
            _put_frames(out, oi, pose, legs, mot.Bd, mot.Sb, mot.Bdd0)
            _put_constraints(out, oi, par[pi, 1], pose, legs, jac.we, jac.ae)
            _put_maps(out, oi, _pose_maps(jac.Qy, pose.zero), Npx, Npy)
            _put_bias(out, oi, par, pi, pose, mot, jac.Jxi, jac.Qy, legs.rho, tau0)


@_jitable
def _put_pose(out, oi, C, eul, xd, yd, S):
    """POSE: q = (C, eul), q' (Euler-angle rates) from x' and y', x, x' and S."""
    Xc, Yc, Zc = C
    phi, th, psi = eul
    _put(out, O_Q, oi, (Xc, Yc, Zc, phi, th, psi))
    _put(out, O_QD, oi, (yd[0], yd[1], xd[2], xd[0], xd[1], yd[2]))
    _put(out, O_X, oi, (phi, th, Zc))
    _put(out, O_XD, oi, xd)
    _put(out, O_S, oi, S)


@_jitable
def _put_task(out, oi, Jx, Jxi, Jd, Mx, bx, Mt, Vt):
    """TASK: J_x, J_x^-1, J_x_dot x_dot, the task-space Mx, bx and the reduced M~, V~."""
    _put33(out, O_JX, oi, Jx)
    _put33(out, O_JXI, oi, Jxi)
    _put(out, O_JD, oi, Jd)
    _put33(out, O_MX, oi, Mx)
    _put(out, O_BX, oi, bx)
    _put33(out, O_MT, oi, Mt)
    _put(out, O_VT, oi, Vt)


@_jitable
def _put_forward(out, oi, frc, si, Jxi, Jd, Mt, Vt):
    """FORWARD: S' = M~^-1 (F - V~) (one refinement step), x'' = J_x^-1 (S' - J_x_dot x_dot)
    for the leg forces F = frc[si] (N)."""
    F = (frc[si, 0], frc[si, 1], frc[si, 2])
    Mti, _ = _inv3(Mt)
    rhs = _sub(F, Vt)
    Sdd = _mv(Mti, rhs)
    Sdd = _add(Sdd, _mv(Mti, _sub(rhs, _mv(Mt, Sdd))))  # one refinement step
    _put(out, O_SDD, oi, Sdd)
    _put(out, O_XDD, oi, _mv(Jxi, _sub(Sdd, Jd)))
    _put(out, O_F, oi, F)


@_jitable
def _put_inverse(out, oi, frc, si, mode, Jx, Jxi, Jd, Mt, Vt):
    """INVERSE: F = M~ S' + V~ (eq. 36) for the commanded frc[si]: x'' in MODE_TASK, else S'."""
    acc = (frc[si, 0], frc[si, 1], frc[si, 2])
    if mode == MODE_TASK:
        xdd = acc
        Sdd = _add(_mv(Jx, xdd), Jd)  # S' = J_x x'' + J_x_dot x_dot
    else:
        Sdd = acc
        xdd = _mv(Jxi, _sub(Sdd, Jd))
    _put(out, O_SDD, oi, Sdd)
    _put(out, O_XDD, oi, xdd)
    _put(out, O_F, oi, _add(_mv(Mt, Sdd), Vt))  # eq. (36)


@_jitable
def _put_leg_accelerations(out, oi, n, l, Bd, Bdd):
    """LACC: the ball joints' accelerations B_i'' and the legs' l_i'' (m/s^2)."""
    lacc = (
        _leg_acceleration(n[0], l[0], Bd[0], Bdd[0]),
        _leg_acceleration(n[1], l[1], Bd[1], Bdd[1]),
        _leg_acceleration(n[2], l[2], Bd[2], Bdd[2]),
    )
    _put(out, O_LDD, oi, lacc)
    _put33(out, O_BDDL, oi, Bdd)


@_jitable
def _put_frames(out, oi, pose, legs, Bd, Sb, Bdd0):
    """ALL, the frames and the legs: T, E, E_b, rho, B, L, n, B', n' = (B' - (B' . n) n) / l
    and B'' at x'' = 0."""
    l = legs.l
    n = legs.n
    _put33(out, O_T, oi, pose.T)
    _put33(out, O_E, oi, pose.E)
    _put33(out, O_EB, oi, pose.Eb)
    _put33(out, O_RHO, oi, legs.rho)
    _put33(out, O_B, oi, legs.B)
    _put33(out, O_LV, oi, legs.L)
    _put33(out, O_N3, oi, n)
    _put33(out, O_BD, oi, Bd)
    n_dot = (
        _scale(1.0 / l[0], _sub(Bd[0], _scale(Sb[0], n[0]))),
        _scale(1.0 / l[1], _sub(Bd[1], _scale(Sb[1], n[1]))),
        _scale(1.0 / l[2], _sub(Bd[2], _scale(Sb[2], n[2]))),
    )
    _put33(out, O_NDOT, oi, n_dot)
    _put33(out, O_BDD0, oi, Bdd0)


@_jitable
def _put_constraints(out, oi, r, pose, legs, we, ae):
    """ALL, the constraint rows: W (eq. 14), the plane rows, and the paper's rows 4-6 of
    eq. (15) (platform radius ``r``, m), columns in q order (Xc, Yc, Zc, phi, theta, psi)."""
    cf, sf, ct, st, cp, sp = pose.trig
    z0 = pose.zero
    one = 1.0 + z0
    for i in range(3):
        _put(out, O_W + 6 * i, oi, legs.n[i])
        _put(out, O_W + 6 * i + 3, oi, we[i])
        _put(out, O_AP + 6 * i, oi, legs.u[i])
        _put(out, O_AP + 6 * i + 3, oi, ae[i])
    a25 = ((cf + ct) ** 2 + sf * sf * st * st) / (1.0 + cf * ct)
    _put(
        out,
        O_AC,
        oi,
        (
            -2.0 + z0,
            z0,
            z0,
            r * (cf * st * sp + sf * cp),
            r * (sf * ct * sp - st * cp),
            r * (sf * st * cp + sp * (cf - ct)),
        ),
    )
    _put(out, O_AC + 6, oi, (z0, one, z0, z0, r * st * sp, -r * ct * cp))
    _put(out, O_AC + 12, oi, (z0, z0, z0, st, sf, a25))


@_jitable
def _put_maps(out, oi, Q, Npx, Npy):
    """ALL, Q = dq/dx (``Q = (dC/dx, d eul/dx)``) and N (rows x ``Npx`` and y ``Npy`` of the
    paper's J, see :func:`_paper_inverse`), rows in q order (Xc, Yc, Zc, phi, theta, psi)."""
    _put33(out, O_QQ, oi, Q[0])
    _put33(out, O_QQ + 9, oi, Q[1])
    # N: the first three columns of the inverse of the paper's J^-1, as eq. (26) defines it
    _put33(out, O_NN, oi, (Npy[0], Npy[1], Npx[2]))
    _put33(out, O_NN + 9, oi, (Npx[0], Npx[1], Npy[2]))


@_jitable
def _put_bias(out, oi, par, pi, pose, mot, Jxi, Qy, rho, tau0):
    """ALL, the accelerations at zero input and the 6-D model: N_dot S, B_i'' at S' = 0,
    q'' at x'' = 0, omega, omega_b, E_b^T I E_b and V (eq. 23; ``tau0`` from
    :func:`_task_terms`)."""
    Iv = (par[pi, 3], par[pi, 4], par[pi, 5])
    z0 = pose.zero
    cy = mot.cy
    Eb = pose.Eb
    # N_dot S = q''(S' = 0) = q''(x'' = 0) - N J_x_dot x_dot
    zx = _mv(Jxi, mot.Jd)
    zy = _mv(Qy, zx)
    NdS = (cy[0] - zy[0], cy[1] - zy[1], -zx[2], -zx[0], -zx[1], cy[2] - zy[2])
    _put(out, O_NDS, oi, NdS)
    # B_i'' at S' = 0 (q'' = N_dot S)
    aS = _add(_mv(pose.E, (NdS[3], NdS[4], NdS[5])), mot.a0)
    _put33(out, O_BDDS, oi, _ball_accelerations((NdS[0], NdS[1], NdS[2]), aS, rho, mot.ww))
    _put(out, O_QDD0, oi, (cy[0], cy[1], z0, z0, z0, cy[2]))
    _put(out, O_W3, oi, mot.w)
    _put(out, O_WB, oi, mot.wb)
    IEb = (_scale(Iv[0], Eb[0]), _scale(Iv[1], Eb[1]), _scale(Iv[2], Eb[2]))
    _put33(out, O_MR, oi, _mm(_tr(Eb), IEb))
    _put(out, O_V, oi, (z0, z0, par[pi, 2] * par[pi, 6] + z0))
    _put(out, O_V + 3, oi, _mtv(Eb, tau0))


@_jitable
def _leg_terms(par, pi, Mx, bx, pose, legs, jac, mot):
    """``Mx + Mx_leg``, ``bx + bx_leg``: the legs with mass (``rps3_mj.model.legs``) in task
    space. Leg i's Lagrange equations in its own (beta_i, l_i), mapped by virtual power with
    ``beta' = G_i x'``, ``G_i = (Qt^T e_i + (E Qr)^T (rho_i x e_i)) / l_i`` (``e_i = t_i x n_i``,
    ``B_i' = Qt x' + omega x rho_i``, ``omega = E Qr x'``), and ``l' = J_x x'``:
    ``Mx_leg = sum_i J(l_i) G_i G_i^T + m_r J_i J_i^T``,
    ``bx_leg = sum_i G_i Q_beta,i + J_i (m_r l''_0,i + Q_l,i)`` with ``l''_0 = J_x_dot x'`` and
    ``beta''_0 = (e_i . B_i''|x''=0 - 2 beta_i' l_i') / l_i`` in Q_beta (legs.py docstring)."""
    g = par[pi, 6]
    l = legs.l
    n = legs.n
    rho = legs.rho
    u = legs.u
    Bd = mot.Bd
    Bdd0 = mot.Bdd0
    S = mot.Sb
    Jx = jac.Jx
    Jd = mot.Jd
    Qt, Qr = _pose_maps(jac.Qy, pose.zero)
    QrE = _mm(pose.E, Qr)
    mc = par[pi, 7]
    dc = par[pi, 8]
    Ic = par[pi, 9]
    mr = par[pi, 10]
    dr = par[pi, 11]
    Ir = par[pi, 12]
    m0 = Mx[0]
    m1 = Mx[1]
    m2 = Mx[2]
    b = bx
    for i in range(3):
        ni = n[i]
        ti = u[i]
        li = l[i]
        e = (ti[1] * ni[2], -ti[0] * ni[2], ti[0] * ni[1] - ti[1] * ni[0])
        bd = _dot(Bd[i], e) / li
        G = _scale(1.0 / li, _add(_mtv(Qt, e), _mtv(QrE, _cross(rho[i], e))))
        bb = (_dot(Bdd0[i], e) - 2.0 * bd * S[i]) / li
        arm = li - dr
        Jl = mc * dc * dc + Ic + mr * arm * arm + Ir
        hd = mr * arm
        h = mc * dc + hd
        qb = Jl * bb + 2.0 * hd * S[i] * bd - g * h * (ni[0] * ti[1] - ni[1] * ti[0])
        ql = mr * Jd[i] - hd * bd * bd + g * mr * ni[2]
        Ji = Jx[i]
        m0 = _add(m0, _add(_scale(Jl * G[0], G), _scale(mr * Ji[0], Ji)))
        m1 = _add(m1, _add(_scale(Jl * G[1], G), _scale(mr * Ji[1], Ji)))
        m2 = _add(m2, _add(_scale(Jl * G[2], G), _scale(mr * Ji[2], Ji)))
        b = _add(b, _add(_scale(qb, G), _scale(ql, Ji)))
    return (m0, m1, m2), b


@_jitable
def _paper_inverse(r, trig, we, Wy, Wx):
    """The inverse J of the paper's J^-1 (eq. 15) from its block structure.

    Returns (cond_F, N_x, N_y): the Frobenius condition number of J^-1 with the angle columns
    scaled by 1/r (a common length unit), an upper bound of the 2-norm one (``cond_2 <=
    cond_F``), and the rows x = (phi, theta, Zc) and y = (Xc, Yc, psi) of N (the first three
    columns of J). The block inverse: with ``K = A'_y^-1`` (A'_y, the paper's
    constraint rows in the (Xc, Yc, psi) columns, is upper triangular) and
    ``J' = W_x - W_y K A'_x``: rows y of the inverse ``[-K A'_x J'^-1, K + K A'_x J'^-1 W_y K]``,
    rows x ``[J'^-1, -J'^-1 W_y K]``.
    """
    cf, sf, ct, st, cp, sp = trig
    a03 = r * (cf * st * sp + sf * cp)
    a04 = r * (sf * ct * sp - st * cp)
    a05 = r * (sf * st * cp + sp * (cf - ct))
    a14 = r * st * sp
    a15 = -r * ct * cp
    a25 = ((cf + ct) ** 2 + sf * sf * st * st) / (1.0 + cf * ct)
    z = 0.0 * cf
    K = ((-0.5 + z, z, a05 / (2.0 * a25)), (z, 1.0 + z, -a15 / a25), (z, z, 1.0 / a25))
    Ax = ((a03, a04, z), (z, a14, z), (st, sf, z))
    KAx = _mm(K, Ax)
    WyKAx = _mm(Wy, KAx)
    Jp = (_sub(Wx[0], WyKAx[0]), _sub(Wx[1], WyKAx[1]), _sub(Wx[2], WyKAx[2]))
    Jpi, _ = _inv3(Jp)
    Xx1 = _mm(Jpi, _mm(Wy, K))  # minus the right block of the x rows
    Xy0 = _mm(KAx, Jpi)  # minus the left block of the y rows
    Xy1 = _mm(KAx, Xx1)
    r2 = r * r
    # rows of D J: y rows Xc, Yc (x 1), psi (x r); x rows phi, theta (x r), Zc (x 1)
    fy = (1.0, 1.0, r2)
    fx = (r2, r2, 1.0)
    inv2 = z
    for i in range(3):
        Ky = _add(K[i], Xy1[i])
        inv2 = inv2 + fy[i] * (_dot(Xy0[i], Xy0[i]) + _dot(Ky, Ky))
        inv2 = inv2 + fx[i] * (_dot(Jpi[i], Jpi[i]) + _dot(Xx1[i], Xx1[i]))
    fwd2 = 3.0 + (_dot(we[0], we[0]) + _dot(we[1], we[1]) + _dot(we[2], we[2])) / r2
    fwd2 = (
        fwd2
        + 5.0
        + (
            a03 * a03
            + a04 * a04
            + a05 * a05
            + a14 * a14
            + a15 * a15
            + st * st
            + sf * sf
            + a25 * a25
        )
        / r2
    )
    return np.sqrt(fwd2 * inv2), Jpi, _scale3(-1.0, Xy0)


@_jitable
def _scale3(s, M):
    return (_scale(s, M[0]), _scale(s, M[1]), _scale(s, M[2]))


#: The per-state kernel under its public name, for compiled code in other modules (call
#: :func:`register_jitables` first and compile with :func:`rps3_mj.model.jit.compile_cached`
#: listing this module as a dependency): ``fill_kernel(par, pi, pos, vel, frc, si, mode,
#: flags, out, oi)`` writes state ``si`` (rows of the (n, 3|6) arrays pos, vel, frc) with
#: parameter row ``pi`` of ``par`` (``Model.kpar``) into column ``oi`` of ``out`` (ROWS, m);
#: ``flags`` an OR of the groups (plus :data:`LEGS` for legs with mass), ``mode`` one of
#: MODE_POSE, MODE_TASK, MODE_QD; fields at the row offsets ``O_*`` (e.g. ``O_F``).
#: Plain Python until :func:`register_jitables` makes it the numba dispatcher of ``_fill``.
fill_kernel: Any = _fill

_DISPATCHER_LOCK = threading.Lock()


@_jitable
def passes(buf, j, z, tol, stroke, cmax, margin):
    """The validated entry points' conditions on a filled state, as one predicate (the
    checks of :mod:`rps3_mj.model.checks` decide the same conditions with their messages):
    ``Zc = z > 0``, ``cos(phi) + cos(theta) > margin`` (``checks.domain``), every ball joint
    within ``tol (1 - margin)`` (m) of its leg plane (``checks.manifold``), the legs within
    ``stroke = (l_min, l_max)`` by ``margin`` (``checks.stroke``) and the condition bound of
    J^-1 below ``cmax`` (``checks.conditioning``'s fast pass). Column ``j`` of the (ROWS, n)
    buffer ``buf``: an int in compiled code (then z, the stroke are floats and the result a
    bool), or ``slice(None)`` on the numpy path (arrays of the n states, a bool array)."""
    good = (z > 0.0) & (buf[O_DEN, j] > margin) & (buf[O_COND, j] <= cmax)
    for k in range(3):
        lk = buf[O_L + k, j]
        good = (
            good
            & (np.abs(buf[O_RES + k, j]) <= tol * (1.0 - margin))
            & (lk >= stroke[0] + margin)
            & (lk <= stroke[1] - margin)
        )
    return good


def register_jitables() -> None:
    """Register the kernel's helpers with numba and make :data:`fill_kernel` ONE compiled
    function (a numba dispatcher, cached on disk) shared by every compiled caller (imports
    numba).

    One dispatcher, not a ``register_jitable`` overload: numba keys an overload's compiled
    code on the caller's compile flags (parallel or not, top-level or nested), so the core
    (~6 s of CPU to compile) was compiled again for every kind of caller, three times in one
    ``rps3 simulate`` on an empty cache (measured; ``validate/bench.py`` ``cold_start``). A
    dispatcher compiles once per argument types, and every caller passes the same ones.
    """
    global fill_kernel
    import numba

    from rps3_mj.model import jit

    # LLVM inlines the helpers (the kernel's steps among them) into the one compiled kernel:
    # as calls they passed their records of tuples field by field (the hot batch ~1.6x
    # slower, measured); inlined by numba (IR level) they doubled the compile time
    jit.register(_JITABLE, llvm_inline=True)
    with _DISPATCHER_LOCK:
        if fill_kernel is _fill:
            fill_kernel = numba.njit(
                [_fill_signature(numba.types)], cache=True, nogil=True, error_model="numpy"
            )(_fill)


def _fill_signature(t: Any) -> tuple[Any, ...]:
    """The one signature :data:`fill_kernel` is compiled for (given explicitly: called from
    compiled code with constant arguments, a lazy dispatcher would compile a variant per
    combination of literal values). Every array is a writable 2-D float64 array of any layout
    (C-contiguous ones convert; ``out`` is a column slice in :func:`_run_chunked`), every
    index, mode and flag an int64 (constants convert)."""
    a = t.float64[:, :]
    i = t.int64
    return (a, i, a, a, a, i, i, i, a, i)


def _fill_loop(par, pos, vel, frc, mode, flags, out):  # compiled by numba (see _kernel)
    nb = pos.shape[0]
    one_set = par.shape[0] == 1
    for i in range(nb):
        fill_kernel(par, 0 if one_set else i, pos, vel, frc, i, mode, flags, out, i)


#: Batches at least this large are split over the cores: chunks of states handed to a pool of
#: threads (one per core), each running the serial compiled loop (``nogil``) on its chunk.
#: Threads take the next chunk when done (dynamic scheduling), so a core busy with another
#: process slows the batch down by its share only; numba's prange splits the batch statically
#: in halves and waited for the slower half (measured here: 2 threads slower than 1 whenever
#: the second core was busy). Any thread may call it (no numba threading layer is launched).
PARALLEL_MIN = 50_000
#: Chunks per worker thread of a parallel batch (load balance vs. per-chunk overhead ~20 us).
PARALLEL_CHUNKS_PER_WORKER = 4

_POOL: list[Any] = []
_POOL_LOCK = threading.Lock()


def _pool() -> Any:
    """The core's thread pool (one thread per core), made at the first parallel batch."""
    with _POOL_LOCK:
        if not _POOL:
            from concurrent.futures import ThreadPoolExecutor

            _POOL.append(
                ThreadPoolExecutor(max_workers=os.cpu_count() or 1, thread_name_prefix="rps3-core")
            )
        return _POOL[0]


def _run_chunked(par, P, Vl, Fr, mode, what, buf) -> None:
    """The serial kernel over chunks of the batch on the thread pool (see PARALLEL_MIN)."""
    kernel = _kernel()
    nb = P.shape[0]
    workers = os.cpu_count() or 1
    size = -(-nb // (PARALLEL_CHUNKS_PER_WORKER * workers))
    per_state = par.shape[0] != 1
    per_force = Fr.shape[0] == nb

    def run(s: int) -> None:
        e = min(s + size, nb)
        kernel(
            par[s:e] if per_state else par,
            P[s:e],
            Vl[s:e],
            Fr[s:e] if per_force else Fr,
            mode,
            what,
            buf[:, s:e],
        )

    for f in [_pool().submit(run, s) for s in range(0, nb, size)]:
        f.result()


@functools.cache
def _kernel() -> Any:
    """The numba-compiled batch loop (compiled, or loaded from numba's cache, on first use)."""
    import numba

    register_jitables()
    return numba.njit(cache=True, nogil=True, error_model="numpy")(_fill_loop)


def _screened_forward_loop(par, pos, vel, frc, flags, tol, lmin, lmax, cmax, sdd):
    """Forward dynamics of one parameter set (row 0 of ``par``) for the states ``pos`` = q,
    ``vel`` = S, ``frc`` = F, S' into ``sdd``, judging every state with the validated entry
    points' predicates (see :func:`screened_forward`); False at the first state that does not
    pass them all (the rest of ``sdd`` is then unset)."""
    scratch = np.empty((_ROWS, 1))
    for i in range(pos.shape[0]):
        fin = True
        for j in range(6):
            fin = fin and np.isfinite(pos[i, j])
        for j in range(3):
            fin = fin and np.isfinite(vel[i, j]) and np.isfinite(frc[i, j])
        if not fin:
            return False
        fill_kernel(par, 0, pos, vel, frc, i, MODE_POSE, flags, scratch, 0)
        if not passes(scratch, 0, pos[i, 2], tol, (lmin, lmax), cmax, 0.0):
            return False
        for j in range(3):
            sdd[i, j] = scratch[O_SDD + j, 0]
    return True


@functools.cache
def _screened_kernel() -> Any:
    import numba

    register_jitables()
    return numba.njit(cache=True, nogil=True, error_model="numpy")(_screened_forward_loop)


def screened_forward(
    params: Params,
    q: ArrayLike,
    S: ArrayLike,
    F: ArrayLike,
    *,
    manifold_tol: float,
    cond_max: float,
) -> NDArray[np.float64] | None:
    """Forward dynamics S' (..., 3) of a batch that certainly passes every check of
    :func:`rps3_mj.model.dynamics.forward_dynamics`, else None (the caller then runs its
    validated path, which raises the right error or returns the same numbers).

    One compiled pass per state: the kernel (``fill(..., what=COND, forces=F)``: the same
    flags, so S' is bit-identical) followed by the predicates of the checks on the quantities
    it computed anyway: every entry of q, S, F finite (:func:`rps3_mj.inputs.batch`),
    ``cos(phi) + cos(theta) > 0`` and ``Zc > 0`` (``checks.domain``), ``|u_i . B_i| <=
    manifold_tol`` (``checks.manifold``), ``l_min <= l_i <= l_max`` (``checks.stroke``),
    ``cond_bound <= cond_max`` (``checks.conditioning``: its fast pass). Nothing is written
    for the other rows of the (ROWS, n) buffer and no buffer of them is allocated.

    None also when this path does not apply: numpy backend, q/S/F not (n, 6)/(n, 3)/(n, 3)
    arrays of one batch shape with n >= 1, or a batch of parameter sets.
    """
    if _env_backend() != "numba" or not isinstance(params, Params):
        return None
    qa = np.asarray(q, dtype=float)
    Sa = np.asarray(S, dtype=float)
    Fa = np.asarray(F, dtype=float)
    if not (
        qa.ndim >= 2
        and qa.shape[-1] == 6
        and Sa.shape[-1:] == Fa.shape[-1:] == (3,)
        and qa.shape[:-1] == Sa.shape[:-1] == Fa.shape[:-1]
    ):
        return None
    shape = qa.shape[:-1]
    nb = math.prod(shape)
    if nb == 0:
        return None
    P, Vl, Fr = _flat(qa, shape), _flat(Sa, shape), _flat(Fa, shape)
    m = model(params)
    flags = COND | FORWARD | (_LEGS if m.has_legs else 0)
    lmin = -math.inf if params.l_min is None else float(params.l_min)
    lmax = math.inf if params.l_max is None else float(params.l_max)
    out = np.empty((nb, 3))
    kernel = _screened_kernel()
    args = (flags, float(manifold_tol), lmin, lmax, float(cond_max))
    if nb >= PARALLEL_MIN and (os.cpu_count() or 1) > 1:
        size = -(-nb // (PARALLEL_CHUNKS_PER_WORKER * (os.cpu_count() or 1)))
        futures = [
            _pool().submit(
                kernel,
                m._kpar,
                P[s : s + size],
                Vl[s : s + size],
                Fr[s : s + size],
                *args,
                out[s : s + size],
            )
            for s in range(0, nb, size)
        ]
        done = [f.result() for f in futures]  # wait for every chunk (a generator would stop early)
        ok = all(done)
    else:
        ok = kernel(m._kpar, P, Vl, Fr, *args, out)
    return out.reshape(shape + (3,)) if ok else None


# --------------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------------
class Data:
    """Per-state quantities of a batch, filled once by :func:`fill`.

    Every field is an array with the batch shape ``shape`` leading, base frame, SI units.
    Groups (what :func:`fill` was asked for; DIAG always):

    * DIAG: ``res`` (3,) plane residuals u_i . B_i (m); ``den`` cos(phi) + cos(theta);
      ``det_Jx`` det(J_x); ``l`` (3,) leg lengths (m).
    * COND: ``cond_bound``, Frobenius condition number of the column-scaled paper J^-1
      (>= the 2-norm one).
    * POSE: ``q`` (6,), ``qd`` (6,) (Euler-angle rates), ``x``, ``xd``, ``S`` (3,).
    * TASK: ``Jx`` (3, 3) = dl/dx, ``Jx_inv``, ``Jd_xd`` (3,) = J_x_dot x_dot (m/s^2); task-space
      ``Mx`` (3, 3), ``bx`` (3,) (``Mx x'' + bx = J_x^T F``); reduced ``Mt`` (3, 3) = M~ (kg),
      ``Vt`` (3,) = V~ (N) (``M~ S' + V~ = F``).
    * FORWARD (needs forces): ``S_dot`` (3,) = M~^-1 (F - V~) (m/s^2), ``xdd`` (3,).
    * ALL: ``T``, ``E``, ``Eb`` (3, 3); per leg (rows i): ``rho`` = T b_i, ``B``, ``L``, ``n``,
      ``Bd`` (B_i'), ``n_dot``, ``B_ddot0`` (B_i'' at x'' = 0); ``W`` (3, 6) = dl/dq,
      ``A_plane`` (3, 6) (rows of the plane constraints u_i . B_i = 0), ``A_paper`` (3, 6) (rows
      4-6 of eq. 15), ``Q`` (6, 3) = dq/dx, ``N`` (6, 3), ``NdS`` (6,) = N_dot S, ``qdd0`` (6,)
      = q'' at x'' = 0, ``Mr`` (3, 3) = E_b^T I E_b, ``V`` (6,), ``omega``, ``omega_b`` (3,);
      computed on access: ``M`` (6, 6), ``Jinv`` (6, 6), ``JB`` (3, 3, 3) = dB_i/dS, ``g``.
    """

    def __init__(
        self, buf: NDArray[np.float64], shape: tuple[int, ...], flags: int, model: Model
    ) -> None:
        self._buf = buf
        self.shape = shape
        self.flags = flags | DIAG
        self.model = model

    @property
    def rows(self) -> NDArray[np.float64]:
        """The filled (ROWS, n) buffer itself (fields at the row offsets ``O_*``; what
        :func:`passes` reads on the numpy path)."""
        return self._buf

    def __getattr__(self, name: str) -> NDArray[np.float64]:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            k, size, fshape, group = _LAYOUT[name]
        except KeyError:
            raise AttributeError(f"Data has no field {name!r}") from None
        if not self.flags & group:
            raise AttributeError(
                f"Data.{name} was not computed: fill(..., what=...) needs the "
                f"{_GROUP_NAMES[group]} group"
            )
        return self._buf[k : k + size].T.reshape(self.shape + fshape)

    @property
    def g(self) -> NDArray[np.float64]:
        """Gravity vector (..., 3) in the base frame (m/s^2), per parameter set: (0, 0, -g)."""
        gv = np.zeros(self.model.par.shape[:1] + (3,))
        gv[:, 2] = -self.model.par[:, 6]
        return gv.reshape(self.model.shape + (3,))

    @property
    def M(self) -> NDArray[np.float64]:
        """6-D mass matrix blockdiag(m_p I, E_b^T I E_b) (..., 6, 6) of eq. (23)."""
        out = np.zeros(self.shape + (6, 6))
        mp = self.model.par[:, 2].reshape(self.model.shape)
        for k in range(3):
            out[..., k, k] = mp
        out[..., 3:, 3:] = self.Mr
        return out

    @property
    def Jinv(self) -> NDArray[np.float64]:
        """The paper's inverse Jacobian (eq. 15) (..., 6, 6): rows W, then A_paper."""
        return np.concatenate([self.W, self.A_paper], axis=-2)

    @property
    def JB(self) -> NDArray[np.float64]:
        """dB_i/dS (..., 3 legs, 3, 3): ``B_i' = JB_i S = (N_t - [rho_i]x E N_r) S``."""
        N = self.N
        Nt, Wr = N[..., :3, :], self.E @ N[..., 3:, :]  # C' = Nt S, omega = Wr S
        a = self.rho
        z = np.zeros(a.shape[:-1])
        skew = np.stack(
            [
                np.stack([z, -a[..., 2], a[..., 1]], -1),
                np.stack([a[..., 2], z, -a[..., 0]], -1),
                np.stack([-a[..., 1], a[..., 0], z], -1),
            ],
            -2,
        )
        return Nt[..., None, :, :] - skew @ Wr[..., None, :, :]


_NO_INPUT = np.zeros((1, 6))  # placeholder input (never read); writable like the others


@functools.cache
def _env_backend() -> str:
    return default_backend()


def active_backend() -> str:
    """The backend :func:`fill` uses now (:func:`default_backend`, read once, or the one of an
    enclosing :func:`backend` block)."""
    return _env_backend()


def fill(
    m: Model,
    pos: ArrayLike,
    vel: ArrayLike | None = None,
    *,
    task: bool = False,
    forces: ArrayLike | None = None,
    accel: ArrayLike | None = None,
    qdd: ArrayLike | None = None,
    what: int = POSE | TASK,
    backend: str | None = None,
) -> Data:
    """Evaluate every per-state quantity once (no input validation).

    Args:
        m: the model (one parameter set, or a batch whose shape broadcasts with the states').
        pos: (..., 6) poses q, or with ``task=True`` (..., 3) x = (phi, theta (rad), Zc (m)).
        vel: (..., 3) leg rates S (m/s), or x_dot with ``task=True``; with a pose, (..., 6)
            pose rates q_dot (Euler-angle rates; taken as given, even off the tangent space:
            the 6-D functions). Default 0.
        task: the state is (x, x_dot) instead of (q, S).
        forces: (..., 3) leg forces F (N): forward dynamics (FORWARD group: S_dot, xdd, F).
        accel: (..., 3) commanded accelerations, x'' with ``task=True`` else S': inverse
            dynamics (INVERSE group: F = M~ S' + V~, S_dot, xdd).
        qdd: (..., 6) pose accelerations q'' (needs a (..., 6) q_dot): leg accelerations
            (LACC group: l_ddot).
        what: groups to write, an OR of ``COND, POSE, TASK, ALL`` (DIAG always).
        backend: ``"numba"`` or ``"numpy"`` (default :func:`default_backend`, read once).

    Returns:
        :class:`Data`, batch shape = broadcast of the model's and the inputs' batch shapes.
    """
    pos = np.asarray(pos, dtype=float)
    vel = _NO_INPUT[0, :3] if vel is None else np.asarray(vel, dtype=float)
    mode = MODE_TASK if task else (MODE_QD if vel.shape[-1] == 6 else MODE_POSE)
    what &= ~(FORWARD | INVERSE | LACC)
    extra = None
    if forces is not None:
        extra, what = forces, what | FORWARD
    if accel is not None:
        if extra is not None:
            raise ValueError("give at most one of forces, accel, qdd")
        extra, what = accel, what | INVERSE
    if qdd is not None:
        if extra is not None:
            raise ValueError("give at most one of forces, accel, qdd")
        extra, what = qdd, what | LACC
    if extra is not None:
        extra = np.asarray(extra, dtype=float)
    if pos.ndim == 1 and vel.ndim == 1 and m.shape == () and (extra is None or extra.ndim == 1):
        # one state: the common hot-loop case, no broadcasting to work out
        shape: tuple[int, ...] = ()
        nb = 1
        P = pos.reshape(1, -1) if pos.flags.writeable else pos.reshape(1, -1).copy()
        Vl = vel.reshape(1, -1) if vel.flags.writeable else vel.reshape(1, -1).copy()
        Fr = (
            _NO_INPUT
            if extra is None
            else (extra.reshape(1, -1) if extra.flags.writeable else extra.reshape(1, -1).copy())
        )
        par = m._kpar
    else:
        shapes = [pos.shape[:-1], vel.shape[:-1], m.shape]
        if extra is not None:
            shapes.append(extra.shape[:-1])
        shape = _broadcast(shapes)
        nb = math.prod(shape)
        P = _flat(pos, shape)
        Vl = _flat(vel, shape)
        Fr = _flat(extra, shape) if extra is not None else _NO_INPUT
        if m.shape in ((), shape):
            par = m._kpar
        else:
            par = np.array(
                np.broadcast_to(m.par.reshape(m.shape + (_NPAR,)), shape + (_NPAR,)).reshape(
                    -1, _NPAR
                ),
                order="C",
            )
    buf = np.empty((_ROWS, nb))
    if m.has_legs:
        what |= _LEGS
    backend = _env_backend() if backend is None else backend
    if backend == "numba":
        if nb >= PARALLEL_MIN and (os.cpu_count() or 1) > 1:
            _run_chunked(par, P, Vl, Fr, mode, what, buf)
        elif nb:
            _kernel()(par, P, Vl, Fr, mode, what, buf)
    elif backend == "numpy":
        if nb:
            pi = 0 if par.shape[0] == 1 else slice(None)
            with np.errstate(all="ignore"):
                _fill(par, pi, P, Vl, Fr, slice(None), mode, what, buf, slice(None))
    else:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return Data(buf, shape, what & ~_LEGS, m)


def reduced_from_task(
    Mx: ArrayLike, bx: ArrayLike, Jx_inv: ArrayLike, Jd_xd: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(M~ (..., 3, 3), V~ (..., 3))`` from task-space terms, by the kernel's own assembly
    ``_reduced`` (numpy arrays, batch dimensions leading)."""
    mv = lambda a: np.moveaxis(np.asarray(a, dtype=float), (-2, -1), (0, 1))  # noqa: E731
    Mt, Vt = _reduced(
        mv(Mx),
        np.moveaxis(np.asarray(bx, dtype=float), -1, 0),
        mv(Jx_inv),
        np.moveaxis(np.asarray(Jd_xd, dtype=float), -1, 0),
    )
    return (
        np.moveaxis(np.array([[np.asarray(v) for v in row] for row in Mt]), (0, 1), (-2, -1)),
        np.moveaxis(np.array([np.asarray(v) for v in Vt]), 0, -1),
    )


def _broadcast(shapes: list[tuple[int, ...]]) -> tuple[int, ...]:
    """np.broadcast_shapes with a fast path for equal-or-empty shapes (the usual case)."""
    out: tuple[int, ...] = ()
    for s in shapes:
        if s and s != out:
            if out:
                return np.broadcast_shapes(*shapes)
            out = s
    return out


def _flat(a: NDArray[np.float64], shape: tuple[int, ...]) -> NDArray[np.float64]:
    """``a`` broadcast to ``shape + a.shape[-1:]`` as a C-contiguous (prod(shape), k) array."""
    k = a.shape[-1]
    if a.shape[:-1] == shape and a.flags.c_contiguous and a.flags.writeable:
        return a.reshape(-1, k) if shape else a.reshape(1, k)
    # a fresh writable C array: numba compiles read-only or strided arrays separately
    return np.array(np.broadcast_to(a, shape + (k,)).reshape(-1, k), order="C")
