"""ORACLE (tests only): the scalar single-state TaskModel as it was before the physics core (main at
47e30e7, with the legs helper's leg terms), in plain Python floats (the task-space route: Mx, bx,
J_x). Not part of the library."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from oracle_kinematics import LEG_ANGLES

from rps3_mj import Params
from rps3_mj.model import legs as leg_bodies

__all__ = ["ModelTerms", "TaskModel"]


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
    return (
        v[0] * M[0][0] + v[1] * M[1][0] + v[2] * M[2][0],
        v[0] * M[0][1] + v[1] * M[1][1] + v[2] * M[2][1],
        v[0] * M[0][2] + v[1] * M[1][2] + v[2] * M[2][2],
    )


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
    return (
        (c0 * k, (c * h - b * i) * k, (b * f - c * e) * k),
        (c1 * k, (a * i - c * g) * k, (c * d - a * f) * k),
        (c2 * k, (b * g - a * h) * k, (a * e - b * d) * k),
    )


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
        self._uxy = [(-sa, ca) for ca, sa in self._cs]  # revolute axes u_i (u_iz = 0)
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
        T = (
            (ct * cp, -ct * sp, st),
            (cf * sp + sf * st * cp, cf * cp - sf * st * sp, -sf * ct),
            (sf * sp - cf * st * cp, sf * cp + cf * st * sp, cf * ct),
        )
        E = ((1.0, 0.0, st), (0.0, cf, -sf * ct), (0.0, sf, cf * ct))
        C = (0.5 * p.r * (T[0][0] - T[1][1]), -p.r * T[1][0], z)
        r = p.r
        rho = [
            (
                r * (T[0][0] * ca + T[0][1] * sa),
                r * (T[1][0] * ca + T[1][1] * sa),
                r * (T[2][0] * ca + T[2][1] * sa),
            )
            for ca, sa in self._cs
        ]
        # plane constraints u_i . B_i = 0: rows [u_i^T, (rho_i x u_i)^T E] in q order
        A_y, A_x = [], []
        for (ux, uy), rh in zip(self._uxy, rho, strict=True):
            cu = _cross3(rh, (ux, uy, 0.0))
            ar = _vecmat(cu, E)  # d/d(phi, theta, psi)
            A_y.append((ux, uy, ar[2]))  # columns Xc, Yc, psi
            A_x.append((ar[0], ar[1], 0.0))  # columns phi, theta, Zc
        Ayi = _inv3(A_y)
        Q_y = [tuple(-v for v in _vecmat(row, A_x)) for row in Ayi]  # d(Xc, Yc, psi)/dx
        Qt = (Q_y[0], Q_y[1], (0.0, 0.0, 1.0))  # dC/dx
        Qr = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), Q_y[2])  # d eul/dx
        xdv = (xd0, xd1, xd2)
        Cd = _matvec(Qt, xdv)
        eul_d = _matvec(Qr, xdv)
        fd, td, pd = eul_d
        w = _matvec(E, eul_d)  # base-frame angular velocity
        a0 = (
            td * pd * ct,  # E_dot eul_dot, eq. (3)
            -fd * td * sf - fd * pd * cf * ct + td * pd * sf * st,
            fd * td * cf - fd * pd * sf * ct - td * pd * cf * st,
        )
        w_rho = [_cross3(w, rh) for rh in rho]
        ww_rho = [_cross3(w, v) for v in w_rho]
        bias = [
            ux * (ar[0] + b[0]) + uy * (ar[1] + b[1])
            for (ux, uy), ar, b in zip(
                self._uxy, (_cross3(a0, rh) for rh in rho), ww_rho, strict=True
            )
        ]
        c_y = tuple(-_dot3(row, bias) for row in Ayi)  # (Xc'', Yc'', psi'') at x'' = 0
        c_t = (c_y[0], c_y[1], 0.0)
        # legs
        alpha0 = (a0[0] + E[0][2] * c_y[2], a0[1] + E[1][2] * c_y[2], a0[2] + E[2][2] * c_y[2])
        Qr_E = _matmul(E, Qr)  # omega = Qr_E x_dot
        l, S, Jd_xd, J, leg_rows = [], [], [], [], []
        for P, rh, wr, wwr in zip(self._Pxy, rho, w_rho, ww_rho, strict=True):
            L = (C[0] + rh[0] - P[0], C[1] + rh[1] - P[1], C[2] + rh[2])
            li = math.sqrt(_dot3(L, L))
            n = (L[0] / li, L[1] / li, L[2] / li)
            rn = _cross3(rh, n)
            J.append(tuple(a + b for a, b in zip(_vecmat(n, Qt), _vecmat(rn, Qr_E), strict=True)))
            Bd = (Cd[0] + wr[0], Cd[1] + wr[1], Cd[2] + wr[2])
            Si = _dot3(n, Bd)
            ar = _cross3(alpha0, rh)
            Bdd0 = (c_t[0] + ar[0] + wwr[0], c_t[1] + ar[1] + wwr[1], ar[2] + wwr[2])
            l.append(li)
            S.append(Si)
            Jd_xd.append(_dot3(n, Bdd0) + (_dot3(Bd, Bd) - Si * Si) / li)
            leg_rows.append((li, n, rh, Bd, Bdd0))
        # dynamics: M = blockdiag(m I, Eb^T I Eb), V = [m g ez, Eb^T (I Eb_dot eul' + wb x I wb)]
        Ix, Iy, Iz = self._Ivec
        Tt = tuple(zip(*T, strict=True))
        Eb = _matmul(Tt, E)
        EbQ = _matmul(Eb, Qr)  # omega_b = EbQ x_dot
        IEbQ = tuple(tuple(Ii * v for v in row) for Ii, row in zip(self._Ivec, EbQ, strict=True))
        wb = _matvec(Tt, w)
        ab0 = _matvec(Tt, a0)
        Iwb = (Ix * wb[0], Iy * wb[1], Iz * wb[2])
        cw = _cross3(wb, Iwb)
        Ebc = (Eb[0][2] * c_y[2], Eb[1][2] * c_y[2], Eb[2][2] * c_y[2])  # Eb c_r
        tau = (
            Ix * (ab0[0] + Ebc[0]) + cw[0],
            Iy * (ab0[1] + Ebc[1]) + cw[1],
            Iz * (ab0[2] + Ebc[2]) + cw[2],
        )
        m_p = p.m_p
        Qtt = tuple(zip(*Qt, strict=True))
        EbQt = tuple(zip(*EbQ, strict=True))
        IEbQt = tuple(zip(*IEbQ, strict=True))
        Mx = [
            [m_p * _dot3(Qtt[i], Qtt[j]) + _dot3(EbQt[i], IEbQt[j]) for j in range(3)]
            for i in range(3)
        ]
        ft = (m_p * c_t[0], m_p * c_t[1], m_p * p.g)
        bx = [_dot3(Qtt[i], ft) + _dot3(EbQt[i], tau) for i in range(3)]
        q = np.array([C[0], C[1], z, phi, theta, psi])
        qd = np.array([Cd[0], Cd[1], Cd[2], fd, td, pd])
        if p.legs is not None:
            self._add_legs(Mx, bx, leg_rows, J, Jd_xd, S, Qt, Qr_E)
        return ModelTerms(
            q,
            qd,
            np.array(l),
            np.array(S),
            np.array(J),
            np.array(Jd_xd),
            np.array(Mx),
            np.array(bx),
        )

    def _add_legs(self, Mx, bx, leg_rows, J, Jd_xd, S, Qt, Qr_E) -> None:
        """Add the legs' task-space terms to Mx, bx (in place), as ``rps3_mj.model.legs`` in
        x coordinates: leg i's (beta_i, l_i) equations mapped by ``beta' = G x'``,
        ``l' = J_x x'`` (virtual power); ``G_i = (e_i Qt + (rho_i x e_i) E Qr) / l_i``,
        ``e_i = t_i x n_i``, and ``l''|_{x''=0} = J_x_dot x'``."""
        legs, g = self.params.legs, self.params.g
        for (li, n, rh, Bd, Bdd0), (ux, uy), Ji, ldd0, Si in zip(
            leg_rows, self._uxy, J, Jd_xd, S, strict=True
        ):
            e = (uy * n[2], -ux * n[2], ux * n[1] - uy * n[0])
            beta_d = _dot3(Bd, e) / li
            G = tuple(
                (a + b) / li
                for a, b in zip(_vecmat(e, Qt), _vecmat(_cross3(rh, e), Qr_E), strict=True)
            )
            b_beta = (_dot3(Bdd0, e) - 2.0 * beta_d * Si) / li
            Jl, half_dJ, h = leg_bodies.leg_coefficients(legs, li)
            q_beta = Jl * b_beta + 2.0 * half_dJ * Si * beta_d - g * h * (n[0] * uy - n[1] * ux)
            q_l = legs.rod_mass * ldd0 - half_dJ * beta_d * beta_d + g * legs.rod_mass * n[2]
            for a in range(3):
                bx[a] += G[a] * q_beta + Ji[a] * q_l
                for c in range(3):
                    Mx[a][c] += Jl * G[a] * G[c] + legs.rod_mass * Ji[a] * Ji[c]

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
