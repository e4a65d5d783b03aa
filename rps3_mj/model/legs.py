"""Legs with mass: :class:`LegParams` and the leg bodies' contribution to the reduced model.

Each leg i is two rigid bodies (README, "Conventions"; the MuJoCo model ``rps3_mj.mj.builder``
builds the same bodies):

- the **cylinder**, hinged at the base point P_i about the fixed revolute axis t_i (tangent to the
  base circle). Its centre of mass sits on the leg axis at ``P_i + d_c n_i``;
- the **rod** (piston), sliding along the cylinder. Its centre of mass sits on the leg axis at
  ``B_i - d_r n_i = P_i + (l_i - d_r) n_i``.

Both bodies are bodies of revolution about the leg axis: the inertia about each centre of mass is
``diag(I_t, I_t, I_a)`` in a frame whose z is along n_i (transverse I_t, axial I_a). Both rotate
with the leg, ``omega_i = n_i x n_i' = beta_i' t_i`` (perpendicular to the leg axis, so the axial
inertias never enter the dynamics; they are kept for the MuJoCo model).

Leg i in its own coordinates (beta_i, l_i), beta_i the inclination from the vertical inside the
leg plane (``n_i = cos(beta_i) Z + sin(beta_i) e_i``, e_i the radial unit vector of P_i):

    K_i = 1/2 m_r l_i'^2 + 1/2 J_i(l_i) beta_i'^2,
    J_i(l) = m_c d_c^2 + I_ct + m_r (l - d_r)^2 + I_rt,
    U_i = g h_i(l_i) cos(beta_i),   h_i(l) = m_c d_c + m_r (l - d_r),

so Lagrange's equations of the leg give the generalised forces (inertia + gravity) on beta, l:

    Q_beta = J beta'' + J'(l) l' beta' - g h sin(beta),       J'(l) = 2 m_r (l - d_r),
    Q_l    = m_r l''   - 1/2 J'(l) beta'^2 + g m_r cos(beta).

With the pseudo-velocity S = l' of the reduced model, ``beta' = G S`` (G (..., 3, 3), row i =
``e_beta,i . dB_i'/dS / l_i``, ``e_beta,i = t_i x n_i``) and ``beta'' = G S' + b`` with the bias
``b_i = (e_beta,i . B_i''|_{S'=0} - 2 beta_i' l_i') / l_i``. The principle of virtual power with
the virtual leg velocities ``(delta beta, delta l) = (G, I) delta S`` adds to eq. (36)

    M~_leg = G^T diag(J) G + m_r I,
    V~_leg = G^T (J b + J' S beta' - g h sin(beta)) + (-1/2 J' beta'^2 + g m_r cos(beta)).

The same three legs are assumed identical (one :class:`LegParams` for all). SI units throughout.
Nothing here imports MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: LegParams is spelled rps3_mj.LegParams (rps3_mj.public.ROOT).
__all__ = [
    "CYLINDER_LENGTH",
    "CYLINDER_RADIUS",
    "DENSITY",
    "MATERIAL",
    "ROD_LENGTH",
    "ROD_RADIUS",
    "leg_coefficients",
    "leg_energy",
    "unit_cylinder_mesh",
]

#: Density of the default legs (kg/m^3): aluminium (6061), 2700 kg/m^3.
DENSITY: float = 2700.0
#: Material of the default legs. Both leg meshes are closed (watertight) solid cylinders, so the
#: defaults are solid aluminium bars: the mesh volume times :data:`DENSITY`.
MATERIAL: str = "solid aluminium (6061), 2700 kg/m^3"
#: Radius (m) of the cylinder (actuator body) mesh, as scaled in the MJCF (mj.builder).
CYLINDER_RADIUS: float = 0.025
#: Radius (m) of the rod (piston) mesh, as scaled in the MJCF (mj.builder).
ROD_RADIUS: float = 0.014
#: Length (m) of the cylinder mesh: 0.6 x the home leg length at the paper's geometry,
#: ``0.6 sqrt((R - r)^2 + Zc^2)`` with R - r = 0.1 m, Zc = 0.5 m (mj.builder, HOME_HEIGHT).
CYLINDER_LENGTH: float = 0.6 * math.hypot(0.1, 0.5)
#: Length (m) of the rod mesh (the same as the cylinder's, mj.builder).
ROD_LENGTH: float = CYLINDER_LENGTH

_FIELDS_MASS = ("cylinder_mass", "rod_mass")
_FIELDS_INERTIA = (
    "cylinder_inertia_transverse",
    "cylinder_inertia_axial",
    "rod_inertia_transverse",
    "rod_inertia_axial",
)
_FIELDS_COM = ("cylinder_com", "rod_com")


@dataclass(frozen=True)
class LegParams:
    """Mass properties of each of the three (identical) legs, SI units.

    The default, ``LegParams()``, is :meth:`from_meshes` with its defaults: the volumes of the
    leg meshes (``models/assets/leg_cylinder.stl``, a unit cylinder scaled by the MJCF to
    radius :data:`CYLINDER_RADIUS` / :data:`ROD_RADIUS` and length :data:`CYLINDER_LENGTH`) in
    solid aluminium (:data:`MATERIAL`): a 1.603 kg cylinder and a 0.503 kg rod, 2.106 kg per leg
    (a test recomputes them with trimesh from the committed mesh).

    Attributes:
        cylinder_mass: mass of the cylinder body (kg), hinged at P_i.
        cylinder_com: distance of the cylinder's centre of mass from P_i along the leg,
            towards B_i (m).
        cylinder_inertia_transverse: cylinder inertia about its centre of mass, about any axis
            perpendicular to the leg (kg m^2).
        cylinder_inertia_axial: cylinder inertia about the leg axis (kg m^2).
        rod_mass: mass of the rod body (kg), sliding along the leg, attached to B_i.
        rod_com: distance of the rod's centre of mass from B_i back along the leg, towards P_i (m).
        rod_inertia_transverse, rod_inertia_axial: rod inertia about its centre of mass (kg m^2).
    """

    cylinder_mass: float = 1.6034638841826536
    cylinder_com: float = 0.15297058540778355
    cylinder_inertia_transverse: float = 0.012754713866709032
    cylinder_inertia_axial: float = 0.0004953911401686579
    rod_mass: float = 0.5028462740796802
    rod_com: float = 0.15297058540778355
    rod_inertia_transverse: float = 0.003946560548753628
    rod_inertia_axial: float = 4.871922186424105e-05

    def __post_init__(self) -> None:
        for name in _FIELDS_MASS + _FIELDS_INERTIA + _FIELDS_COM:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ValueError(f"LegParams.{name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"LegParams.{name} must be finite, got {value!r}")
        for name in _FIELDS_MASS + _FIELDS_INERTIA:
            if getattr(self, name) < 0.0:
                raise ValueError(f"LegParams.{name} must be >= 0, got {getattr(self, name)!r}")
        # principal inertias (I_t, I_t, I_a) of a rigid body: triangle inequality I_a <= 2 I_t
        for body in ("cylinder", "rod"):
            it = getattr(self, f"{body}_inertia_transverse")
            ia = getattr(self, f"{body}_inertia_axial")
            if ia > 2.0 * it * (1.0 + 1e-12):
                raise ValueError(
                    f"LegParams.{body}_inertia_axial = {ia!r} violates the triangle inequality of "
                    f"principal inertias (<= 2 x {body}_inertia_transverse = {2.0 * it!r})"
                )

    @property
    def mass(self) -> float:
        """Mass of one leg, cylinder plus rod (kg)."""
        return self.cylinder_mass + self.rod_mass

    def scaled(self, factor: float) -> LegParams:
        """The same legs with every mass and inertia times ``factor`` (>= 0): the same shapes in
        a denser or lighter material. Centre-of-mass distances are unchanged."""
        if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor >= 0.0):
            raise ValueError(f"factor must be finite and >= 0, got {factor!r}")
        return dataclasses.replace(
            self, **{k: factor * getattr(self, k) for k in _FIELDS_MASS + _FIELDS_INERTIA}
        )

    def with_mass(self, mass: float) -> LegParams:
        """The same legs scaled (:meth:`scaled`) to a total mass per leg of ``mass`` (kg)."""
        if not (isinstance(mass, (int, float)) and math.isfinite(mass) and mass >= 0.0):
            raise ValueError(f"mass must be finite and >= 0 (kg), got {mass!r}")
        if self.mass == 0.0:
            raise ValueError("cannot scale massless LegParams to a mass")
        return self.scaled(mass / self.mass)

    def replace(self, **changes: float) -> LegParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """The fields as a plain dict (for metadata)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_meshes(
        cls,
        *,
        density: float = DENSITY,
        cylinder_radius: float = CYLINDER_RADIUS,
        cylinder_length: float = CYLINDER_LENGTH,
        rod_radius: float = ROD_RADIUS,
        rod_length: float = ROD_LENGTH,
        mesh: Any = None,
    ) -> LegParams:
        """Mass properties of solid leg meshes of uniform density, computed with trimesh.

        The cylinder mesh spans ``z in [0, cylinder_length]`` from P_i along the leg; the rod
        mesh spans ``cylinder_length`` back from B_i (as placed by ``mj.builder``).

        Args:
            density: kg/m^3.
            cylinder_radius, cylinder_length, rod_radius, rod_length: the MJCF scale of the
                unit mesh (m).
            mesh: the unit cylinder (radius 1, z from 0 to 1): a ``trimesh.Trimesh`` or a path
                to a mesh file (e.g. ``models/assets/leg_cylinder.stl``); default
                :func:`unit_cylinder_mesh`.

        Raises:
            ValueError: non-positive sizes or density, or a mesh that is not watertight (its
                volume would be meaningless).
        """
        import trimesh  # local import: only needed to derive mass properties

        for name, value in (
            ("density", density),
            ("cylinder_radius", cylinder_radius),
            ("cylinder_length", cylinder_length),
            ("rod_radius", rod_radius),
            ("rod_length", rod_length),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        if mesh is None:
            unit = unit_cylinder_mesh()
        elif isinstance(mesh, (str, os.PathLike)):
            unit = trimesh.load(os.fspath(mesh), force="mesh")
        else:
            unit = mesh.copy()
        if not unit.is_watertight:
            raise ValueError("leg mesh is not watertight: its volume is undefined")

        def props(radius: float, length: float) -> tuple[float, float, float, float]:
            m = unit.copy()
            m.apply_transform(np.diag([radius, radius, length, 1.0]))
            m.density = density
            inertia = np.asarray(m.moment_inertia)  # about the centre of mass, mesh axes
            return (
                float(m.mass),
                float(m.center_mass[2]),
                float(0.5 * (inertia[0, 0] + inertia[1, 1])),
                float(inertia[2, 2]),
            )

        mc, zc, itc, iac = props(cylinder_radius, cylinder_length)
        mr, zr, itr, iar = props(rod_radius, rod_length)
        return cls(
            cylinder_mass=mc,
            cylinder_com=zc,
            cylinder_inertia_transverse=itc,
            cylinder_inertia_axial=iac,
            rod_mass=mr,
            rod_com=rod_length - zr,
            rod_inertia_transverse=itr,
            rod_inertia_axial=iar,
        )


def unit_cylinder_mesh() -> Any:
    """The unit leg mesh as a ``trimesh.Trimesh``: radius 1, z from 0 to 1, 24 sections (the
    same mesh ``mj.builder.visual_meshes`` writes to ``leg_cylinder.stl``)."""
    import trimesh

    cylinder = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=24)
    cylinder.apply_translation([0.0, 0.0, 0.5])
    return cylinder


# ----------------------------------------------------------------------------------------------
# dynamics of the leg bodies


def leg_coefficients(legs: LegParams, l: Any) -> tuple[Any, Any, Any]:
    """``J(l)`` (kg m^2), ``J'(l)/2 = m_r (l - d_r)`` (kg m) and ``h(l)`` (kg m) of the module
    docstring, for leg lengths l (m; a float or an array)."""
    arm = l - legs.rod_com
    J = (
        legs.cylinder_mass * legs.cylinder_com**2
        + legs.cylinder_inertia_transverse
        + legs.rod_mass * arm**2
        + legs.rod_inertia_transverse
    )
    half_dJ = legs.rod_mass * arm
    h = legs.cylinder_mass * legs.cylinder_com + half_dJ
    return J, half_dJ, h


def _beta_direction(t: NDArray[np.float64], n: NDArray[np.float64]) -> NDArray[np.float64]:
    """``e_beta = t_i x n_i`` (..., 3, 3): d n_i / d beta_i, in the leg plane, across the leg."""
    return np.stack(
        [
            t[:, 1] * n[..., 2] - t[:, 2] * n[..., 1],
            t[:, 2] * n[..., 0] - t[:, 0] * n[..., 2],
            t[:, 0] * n[..., 1] - t[:, 1] * n[..., 0],
        ],
        axis=-1,
    )


def leg_energy(
    legs: LegParams, g: float, axes: ArrayLike, l: ArrayLike, n: ArrayLike, B_dot: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kinetic and potential energy (J) of the three legs: ``(K (...), U (...))``.

    ``K = sum_i 1/2 m_r l_i'^2 + 1/2 J(l_i) beta_i'^2``, ``U = sum_i g h(l_i) n_iz`` (zero
    with the centres of mass in the base plane).

    Args:
        legs: leg mass properties; g: gravity (m/s^2, along -Z).
        axes: (3, 3) revolute axes t_i (rows, base frame; ``kinematics.revolute_axes()``).
        l: (..., 3) leg lengths (m); n: (..., 3, 3) leg unit vectors (rows i, base frame).
        B_dot: (..., 3, 3) ball-joint velocities (m/s, base frame).
    """
    l = np.asarray(l, dtype=float)
    n = np.asarray(n, dtype=float)
    Bd = np.asarray(B_dot, dtype=float)
    S = np.sum(Bd * n, axis=-1)
    beta_d = np.sum(Bd * _beta_direction(np.asarray(axes, dtype=float), n), axis=-1) / l
    J, _, h = leg_coefficients(legs, l)
    K = np.sum(0.5 * legs.rod_mass * S**2 + 0.5 * J * beta_d**2, axis=-1)
    U = np.sum(g * h * n[..., 2], axis=-1)
    return K, U
