"""The 3-RPS manipulator as a MuJoCo model: MjSpec builder, loader and state mapping.

Topology (names are part of the public API; external tests use them)::

    world
    ├── leg{i}_cylinder   hinge ``leg{i}_hinge`` at P_i, axis tangent to the base circle
    │   └── leg{i}_rod    slide ``leg{i}_slide`` along the leg, site ``leg{i}_tip`` at B_i
    │       └── platform  (leg 1 only) ball ``platform_ball`` at B_1, origin at C
    └── equality: connect(site ``leg2_tip``, site ``platform_b2``),
                  connect(site ``leg3_tip``, site ``platform_b3``)

Actuators ``leg1``, ``leg2``, ``leg3`` are force motors on the slides (gear 1, N); ``F_i > 0``
extends leg i.

Joint coordinates (chosen with the joints' ``ref`` so that no offset has to be remembered):

- ``leg{i}_slide`` qpos is the leg length ``l_i = |B_i - P_i|`` (m), its qvel is ``S_i = l_dot_i``.
- ``leg{i}_hinge`` qpos is the leg inclination ``beta_i`` (rad) from the vertical inside the leg's
  vertical plane, positive when B_i leans outward (away from the base centre):
  ``n_i = cos(beta_i) Z + sin(beta_i) u_i`` with the radial unit vector
  ``u_i = (cos a_i, sin a_i, 0)``; the hinge axis is ``t_i = Z x u_i = (-sin a_i, cos a_i, 0)``.
- ``platform_ball`` qpos is the quaternion ``[w, x, y, z]`` of the platform relative to the
  leg-1 rod frame, normalised so that it is the identity in the home pose; its qvel is the relative
  angular velocity expressed in the platform (child) frame (rad/s).
- ``qpos0`` (the model's reference configuration) is the home pose (``phi = theta = 0``,
  ``Zc = HOME_HEIGHT``), so a bare XML load shows the mechanism assembled.

Conventions: SI units, radians, base frame XYZ (Z up, X toward P1), pose
``q = [Xc, Yc, Zc, phi, theta, psi]`` with ``T = Rx(phi) Ry(theta) Rz(psi)``; see the package
README. This module never prints and never writes files.

What MJCF cannot express: MuJoCo softens each equality constraint by a regulariser proportional to
``body_invweight0`` of the bodies involved, computed at compile time and not settable from XML.
With near-massless legs that weight is huge and the loops become rubber. :func:`~rps3_mj.mj.builder.build` and
:func:`~rps3_mj.mj.loader.load` therefore rescale ``body_invweight0`` after compiling (see :func:`stiffen_loops`);
a bare ``MjModel.from_xml_path`` (e.g. MuJoCo's viewer) does not.
"""

from __future__ import annotations

import io
import math
from typing import Any

import mujoco
import numpy as np

from rps3_mj.model import dynamics as dyn
from rps3_mj.model import kinematics as kin
from rps3_mj.model.legs import CYLINDER_RADIUS, ROD_RADIUS, LegParams
from rps3_mj.model.params import Params

__all__ = [
    "ACTUATOR_NAMES",
    "HOME_HEIGHT",
    "INVWEIGHT_SCALE",
    "JOINT_NAMES",
    "LEG_MASS",
    "MODEL_FILES",
    "PHYSICAL_CTRLRANGE",
    "SOLVER_ITERATIONS",
    "STROKE",
    "TIMESTEP",
    "build",
    "build_spec",
    "hold_forces",
    "model_xml",
    "physical_params",
    "quat_from_matrix",
    "stiffen_loops",
    "stroke_range",
    "to_xml",
    "visual_meshes",
]

#: Home platform height Zc (m) used for the reference configuration and the ``home`` keyframe.
#: The paper gives no nominal height; 0.5 m puts the legs (0.51 m) near the middle of a
#: plausible stroke.
HOME_HEIGHT: float = 0.5

#: Default mass of each leg (kg), split equally between cylinder and rod. MuJoCo needs a positive
#: mass on every body that carries a joint. The leg inertia shifts the accelerations by about
#: ``3e-2 * leg_mass / kg`` relative (measured: 3.2e-8 at 1e-6 kg, 3.2e-10 at 1e-8 kg), so 1e-8 kg
#: is the paper's massless-leg model to 1e-9; its gravity is cancelled by ``gravcomp`` anyway.
LEG_MASS: float = 1e-8

#: Leg stroke (m) of the shipped physical model (:func:`physical_params`), the slide-joint range
#: of ``models/rps3.xml``. It fits the meshes: cylinder and rod are each ``0.6 l_home`` long
#: (l_home = 0.5099 m), the rod hangs ``0.6 l_home`` back from B_i, so it stays inside the
#: cylinder (its lower end between P_i and the cylinder's top) for ``0.6 l_home <= l <=
#: 1.2 l_home`` = [0.306, 0.612] m; rounded inward to numbers MJCF holds exactly. At zero control
#: the platform rests on the lower limits (level, Zc = sqrt(0.31^2 - (R - r)^2) = 0.293 m).
STROKE: tuple[float, float] = (0.31, 0.61)

#: Actuator force range (N) of the shipped physical model: the range of the sliders in MuJoCo's
#: viewer (its sliders span -1..1 for an unlimited actuator). +-500 N is about 3x the hold
#: force (172 N per leg). Measured on the bare file, 1 s of forces drawn uniformly over the range
#: every 10 ms (5 seeds): the loop gap stays below 7.5e-7 m at +-500 N, 1.05e-6 m at +-1000 N.
#: The paper's controllers run on :func:`~rps3_mj.mj.builder.build` (unlimited) and are not affected.
PHYSICAL_CTRLRANGE: tuple[float, float] = (-500.0, 500.0)

#: ``body_invweight0`` of every body after :func:`stiffen_loops`, as a multiple of the platform's
#: compiled value. Measured (validate/model_vs_mujoco.py, "constraint weighting", committed in
#: docs/model_vs_mujoco/report.md; 1e-8 kg legs): the largest relative gap between ``mj_forward``
#: and the rigid model falls 10x per decade of the scale (1.4e-5 at 1e-2, 1.4e-7 at 1e-4,
#: 1.4e-9 at 1e-6) towards the leg-inertia floor (3.2e-10 at 1e-8); 1e-6 keeps Newton well
#: conditioned and is within 5x of the floor (as models/README.md states).
INVWEIGHT_SCALE: float = 1e-6

JOINT_NAMES: tuple[str, ...] = (
    "leg1_hinge",
    "leg1_slide",
    "leg2_hinge",
    "leg2_slide",
    "leg3_hinge",
    "leg3_slide",
    "platform_ball",
)
ACTUATOR_NAMES: tuple[str, ...] = ("leg1", "leg2", "leg3")

# Solver / integrator settings (justified in models/README.md and the XML header comment).
TIMESTEP: float = 1e-3
SOLVER_ITERATIONS: int = 6
EQ_SOLREF: tuple[float, float] = (0.002, 1.0)
EQ_SOLIMP: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)

# Visual sizes (m); visual only, they do not enter the dynamics.
_PLATE_THICKNESS = 0.02
_CYL_RADIUS = CYLINDER_RADIUS  # the leg meshes' radii; LegParams() derives its mass from them
_ROD_RADIUS = ROD_RADIUS
_JOINT_RADIUS = 0.03
_MESH_FILES = {
    "base_plate": "base_plate.stl",
    "platform_plate": "platform_plate.stl",
    "leg_cylinder": "leg_cylinder.stl",
}

_HEADER_MASSLESS = """
rps3_mj: 3-RPS parallel manipulator (Shahidi et al. 2017), MASSLESS-LEG paper configuration,
generated by validate/make_models.py from rps3_mj.mjmodel.build_spec(Params()). Do not edit by
hand; models/README.md says how every number was derived and measured.

LOAD IT WITH rps3_mj.mjmodel.load(), NOT BARE: MuJoCo softens each loop constraint by the
body_invweight0 of its bodies, computed at compile time and NOT settable in MJCF; with these
near-massless legs it is huge and the loops become rubber. load() rescales body_invweight0 of
every body to {scale} x the platform's value after compiling and restores the full-precision
geometry (this file keeps 6 digits). Loaded bare (e.g. in MuJoCo's viewer) legs 2 and 3 come
off the platform as soon as the forces leave the home equilibrium. For a model that works
bare, open rps3.xml / scene.xml (physical legs).

Coordinates: legN_slide qpos = leg length l_N (m, via joint ref); legN_hinge qpos = leg
inclination from vertical in its plane (rad, + outward); qpos0 = home pose (Zc = {zc} m, level).

Settings, chosen so that mj_step reproduces the paper's massless-leg model:
- integrator {integrator}, timestep {timestep} s (RK4: the loop-closure stabilisation is stiff;
  implicitfast applies its implicit damping after the constraint solve and drifts more).
- solver Newton, tolerance 0 with {iterations} iterations (always run them all: with a tolerance
  Newton stopped early, up to 6e-7 off; 5 iterations reach the 1e-9 floor).
- connect solref {solref}: loop-error time constant = 2 x timestep (the smallest that refsafe
  keeps), critically damped; solimp {solimp}: the maximal impedance 0.9999 at every residual.
- leg mass {leg_mass} kg per leg, gravcomp {gravcomp} (paper: massless legs).
"""

_HEADER_PHYSICAL = """
rps3_mj: 3-RPS parallel manipulator (Shahidi et al. 2017) with PHYSICAL LEGS, generated by
validate/make_models.py from rps3_mj.mjmodel.build_spec(rps3_mj.mjmodel.physical_params(),
ctrlrange={ctrlrange}). Do not edit by hand; models/README.md says how every number was
derived and measured (including what a bare load gives).

Works bare (mujoco.MjModel.from_xml_path, MuJoCo's viewer): with legs of realistic mass the
default constraint weighting keeps the loops closed (measured in models/README.md).
rps3_mj.mjmodel.load() additionally stiffens the loops (body_invweight0, not settable in MJCF)
and restores the full-precision geometry (this file keeps 6 digits).

Legs (rps3_mj.LegParams, 6 digits): {legs}
Each cylinder turns with its hinge (centre of mass on the leg axis, measured from P_i), each rod
slides (centre of mass measured from B_i back along the leg); leg gravity is NOT compensated.
Slide range = stroke [{l_min}, {l_max}] m (the rod stays inside the cylinder mesh), so at zero
control the platform comes to rest on the lower limits. home key: level at Zc = {zc} m with
ctrl = the hold forces of the physical model (rps3_mj.dynamics.inverse_dynamics).

Coordinates: legN_slide qpos = leg length l_N (m, via joint ref); legN_hinge qpos = leg
inclination from vertical in its plane (rad, + outward); qpos0 = home pose (Zc = {zc} m, level).

Settings: integrator {integrator}, timestep {timestep} s; solver Newton, tolerance 0 with
{iterations} iterations; connect solref {solref}, solimp {solimp} (see models/README.md).
"""

# ----------------------------------------------------------------------------------------------
# small geometry helpers (rotations about coordinate axes; quaternions [w, x, y, z])


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_from_matrix(mat: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion [w, x, y, z] of a (3, 3) rotation matrix (MuJoCo's mju_mat2Quat)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=float).ravel())
    return quat


def _home_geometry(params: Params, height: float) -> dict[str, np.ndarray]:
    """Joint points and leg directions of the level home pose at platform height ``height``."""
    ca, sa = np.cos(kin.LEG_ANGLES), np.sin(kin.LEG_ANGLES)
    radial = np.stack([ca, sa, np.zeros(3)], axis=1)
    base = params.R * radial
    tips = params.r * radial + np.array([0.0, 0.0, height])
    length = np.linalg.norm(tips - base, axis=1)
    beta = np.arctan2(params.r - params.R, height) * np.ones(3)
    return {"radial": radial, "base": base, "tips": tips, "length": length, "beta": beta}


# ----------------------------------------------------------------------------------------------
# visual meshes


def visual_meshes() -> dict[str, bytes]:
    """Unit-size visual meshes as binary STL bytes, keyed by file name.

    ``base_plate.stl`` and ``platform_plate.stl``: equilateral triangular prisms with circumradius
    1 and thickness 1 (z from -0.5 to 0.5), a vertex on +x; the platform plate has its corners
    cut (a hexagon with long sides between the ball joints). ``leg_cylinder.stl``: a cylinder of
    radius 1 from z = 0 to z = 1. The MJCF scales them (``mesh scale``) to the parameters, so one
    set of files serves every :class:`Params`. Made with ``trimesh``; deterministic.
    """
    import trimesh  # local import: only needed to build models

    def prism(points: np.ndarray) -> trimesh.Trimesh:
        n = len(points)
        bottom = np.column_stack([points, -0.5 * np.ones(n)])
        top = np.column_stack([points, 0.5 * np.ones(n)])
        vertices = np.vstack([bottom, top, [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]]])
        cb, ct = 2 * n, 2 * n + 1
        faces = []
        for k in range(n):
            k1 = (k + 1) % n
            faces += [[cb, k1, k], [ct, n + k, n + k1], [k, k1, n + k1], [k, n + k1, n + k]]
        return trimesh.Trimesh(vertices=vertices, faces=np.array(faces), process=False)

    tri = np.deg2rad([0.0, 120.0, 240.0])
    base = prism(np.column_stack([np.cos(tri), np.sin(tri)]))
    # hexagon: each triangle corner cut back by 20 deg of the circumcircle
    hexa = np.deg2rad(np.ravel([[a - 20.0, a + 20.0] for a in (0.0, 120.0, 240.0)]))
    platform = prism(np.column_stack([np.cos(hexa), np.sin(hexa)]))
    cylinder = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=24)
    cylinder.apply_translation([0.0, 0.0, 0.5])
    out = {}
    for key, mesh in (
        ("base_plate", base),
        ("platform_plate", platform),
        ("leg_cylinder", cylinder),
    ):
        buffer = io.BytesIO()
        mesh.export(buffer, file_type="stl")
        out[_MESH_FILES[key]] = buffer.getvalue()
    return out


# ----------------------------------------------------------------------------------------------
# builder


def _leg_inertia(mass: float, length: float, radius: float) -> list[float]:
    """Principal inertia (kg m^2) of a solid cylinder about its centre, axis along z."""
    perp = mass * (3.0 * radius**2 + length**2) / 12.0
    return [perp, perp, 0.5 * mass * radius**2]


def _leg_inertials(
    params: Params, leg_mass: float, visual_length: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Inertial attributes (mass, ipos, inertia) of the cylinder and the rod body of a leg.

    Cylinder body frame: origin P_i, z along the leg; rod body frame: origin B_i, z along the
    leg. Physical legs (``params.legs``) are taken exactly from :class:`LegParams`: centre of
    mass at ``+cylinder COM distance`` (from P_i) and ``-rod COM distance`` (from B_i) on z,
    principal inertia ``diag(transverse, transverse, axial)`` about the centre of mass. Without
    ``params.legs``: the paper's near-massless legs, ``leg_mass / 2`` per body as uniform
    cylinders of the visual length.
    """
    legs = params.legs
    if legs is None:
        half = 0.5 * leg_mass
        cyl = {
            "mass": half,
            "ipos": [0.0, 0.0, 0.5 * visual_length],
            "inertia": _leg_inertia(half, visual_length, _CYL_RADIUS),
        }
        rod = {
            "mass": half,
            "ipos": [0.0, 0.0, -0.5 * visual_length],
            "inertia": _leg_inertia(half, visual_length, _ROD_RADIUS),
        }
        return cyl, rod
    for name in ("cylinder_mass", "rod_mass"):
        if not getattr(legs, name) > 0.0:
            raise ValueError(
                f"LegParams.{name} must be > 0 for MuJoCo (a body with a joint needs "
                f"mass), got {getattr(legs, name)!r}; Params(legs=None) is the "
                f"massless-leg model"
            )
    cyl = {
        "mass": float(legs.cylinder_mass),
        "ipos": [0.0, 0.0, float(legs.cylinder_com)],
        "inertia": [float(legs.cylinder_inertia_transverse)] * 2
        + [float(legs.cylinder_inertia_axial)],
    }
    rod = {
        "mass": float(legs.rod_mass),
        "ipos": [0.0, 0.0, -float(legs.rod_com)],
        "inertia": [float(legs.rod_inertia_transverse)] * 2 + [float(legs.rod_inertia_axial)],
    }
    return cyl, rod


def _describe_legs(legs: LegParams) -> str:
    """LegParams in words for the XML header (6 significant digits)."""
    return (
        f"cylinder {legs.cylinder_mass:.6g} kg, centre of mass {legs.cylinder_com:.6g} m "
        f"from P_i,\n  inertia (transverse, axial) {legs.cylinder_inertia_transverse:.6g}, "
        f"{legs.cylinder_inertia_axial:.6g} kg m^2;\n  rod {legs.rod_mass:.6g} kg, centre of "
        f"mass {legs.rod_com:.6g} m from B_i, inertia {legs.rod_inertia_transverse:.6g}, "
        f"{legs.rod_inertia_axial:.6g} kg m^2."
    )


def physical_params(params: Params = Params()) -> Params:
    """``params`` with the realistic legs ``LegParams()`` and the stroke :data:`STROKE`: the
    parameters of the shipped physical model ``models/rps3.xml`` / ``scene.xml``."""
    return params.replace(legs=LegParams(), l_min=STROKE[0], l_max=STROKE[1])


def hold_forces(params: Params = Params(), height: float = HOME_HEIGHT) -> np.ndarray:
    """Leg forces (3,) (N) that hold the level platform at rest at height ``height`` (m).

    Massless legs: by symmetry ``F_i = m_p g l / (3 Zc)`` (the revolute reactions vanish).
    Physical legs (``params.legs``): ``dynamics.inverse_dynamics`` of the physical model at rest
    (the tests check it against MuJoCo's ``mj_inverse``).
    """
    geo = _home_geometry(params, height)
    if params.legs is None:
        return np.full(3, params.m_p * params.g * float(geo["length"][0]) / (3.0 * height))
    return dyn.inverse_dynamics(kin.home_pose(params, height), np.zeros(3), np.zeros(3), params)


def stroke_range(params: Params) -> tuple[float, float] | None:
    """The slide-joint range (m) the builder gives the legs: ``(params.l_min, params.l_max)``
    when both are set, else ``None`` (unlimited, the paper's model)."""
    if params.l_min is not None and params.l_max is not None:
        return (float(params.l_min), float(params.l_max))
    return None


def build_spec(
    params: Params = Params(),
    *,
    leg_mass: float = LEG_MASS,
    leg_gravcomp: bool = True,
    height: float = HOME_HEIGHT,
    integrator: str = "RK4",
    timestep: float = TIMESTEP,
    solref: tuple[float, float] = EQ_SOLREF,
    solimp: tuple[float, float, float, float, float] = EQ_SOLIMP,
    ctrlrange: tuple[float, float] | None = None,
    visual: bool = True,
    actuator_tau: float | None = None,
) -> mujoco.MjSpec:
    """Build the 3-RPS mechanism as an :class:`mujoco.MjSpec` (not compiled).

    Args:
        params: geometry and platform inertia (Table 1; SI units).
        leg_mass: mass of each leg (kg), half in the cylinder (hinge body), half in the rod (slide
            body), each a uniform solid cylinder. Must be > 0 (MuJoCo rejects massless bodies
            that carry joints); the default :data:`LEG_MASS` (1e-8 kg) is the paper's
            massless-leg configuration.
        leg_gravcomp: if True (default) the leg bodies carry ``gravcomp="1"``, so leg gravity is
            cancelled, as in the paper's model. Set False for physical legs (mass sweep).
        height: platform height Zc (m) of the reference configuration ``qpos0`` and the ``home``
            keyframe (level platform).
        integrator: ``"RK4"`` (default), ``"Euler"``, ``"implicit"`` or ``"implicitfast"``.
        timestep: integration step (s).
        solref, solimp: of the two loop-closure ``connect`` constraints.
        ctrlrange: optional symmetric or asymmetric leg-force limits (N); default unlimited.
        visual: include the visual meshes (as in-memory assets) and joint spheres.
        actuator_tau: optional time constant (s) of a first-order lag of each leg actuator:
            MuJoCo's own actuator dynamics, ``dyntype="filter"`` with ``dynprm = tau`` (the
            force is the activation, ``act' = (ctrl - act) / tau``); default none (the force
            is ``ctrl``).

    Returns:
        The spec; ``spec.compile()`` gives a model with the DEFAULT constraint weighting: use
        :func:`~rps3_mj.mj.builder.build` (or apply :func:`stiffen_loops`) for the massless-leg accuracy.
    """
    if not (isinstance(leg_mass, (int, float)) and math.isfinite(leg_mass) and leg_mass > 0.0):
        raise ValueError(f"leg_mass must be positive and finite (kg), got {leg_mass!r}")
    if not (math.isfinite(height) and height > 0.0):
        raise ValueError(f"height must be positive and finite (m), got {height!r}")
    if not (math.isfinite(timestep) and timestep > 0.0):
        raise ValueError(f"timestep must be positive and finite (s), got {timestep!r}")
    if actuator_tau is not None and not (math.isfinite(actuator_tau) and actuator_tau > 0.0):
        raise ValueError(f"actuator_tau must be positive and finite (s), got {actuator_tau!r}")
    if integrator.lower() not in _INTEGRATORS:
        raise ValueError(f"integrator must be one of {sorted(_INTEGRATORS)}, got {integrator!r}")

    geo = _home_geometry(params, height)
    spec = mujoco.MjSpec()
    spec.modelname = "rps3"
    spec.comment = _header(
        params,
        leg_mass=leg_mass,
        leg_gravcomp=leg_gravcomp,
        height=height,
        integrator=integrator,
        timestep=timestep,
        solref=solref,
        solimp=solimp,
        ctrlrange=ctrlrange,
    )
    spec.compiler.autolimits = True
    spec.compiler.degree = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.meshdir = "assets"
    _set_options(spec.option, params, integrator, timestep)

    # cylinder and rod are each 0.6 x the home leg length: they overlap (the leg looks
    # continuous) for leg lengths up to 1.2 x the home length
    visual_length = 0.6 * float(geo["length"][0])
    look = _Look(spec, visual, visual_length)
    if visual:
        _add_assets(spec, params, visual_length)
    base = spec.worldbody.add_body(name="base")
    if visual:
        base.add_geom(
            name="base_plate",
            default=look.vis,
            meshname="base_plate",
            material="base_mat",
            pos=[0.0, 0.0, -0.5 * _PLATE_THICKNESS],
        )
    # physical legs carry their weight; the paper's near-massless ones are compensated
    gravcomp = 1.0 if (params.legs is None and leg_gravcomp) else 0.0
    inertials = _leg_inertials(params, leg_mass, visual_length)
    rods = [
        _add_leg(spec, base, i, geo, look, params=params, inertials=inertials, gravcomp=gravcomp)
        for i in range(3)
    ]
    rod1, frame1 = rods[0]
    _add_platform(rod1, frame1, params, geo, look, height)
    _add_loops_and_actuators(spec, solref, solimp, ctrlrange, actuator_tau)
    _add_home(spec, params, geo, height)
    return spec


_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def _header(
    params: Params,
    *,
    leg_mass: float,
    leg_gravcomp: bool,
    height: float,
    integrator: str,
    timestep: float,
    solref: tuple[float, float],
    solimp: tuple[float, float, float, float, float],
    ctrlrange: tuple[float, float] | None,
) -> str:
    """The XML header comment: what the model is and why its settings are what they are."""
    common = dict(
        zc=height,
        solref=" ".join(f"{v:g}" for v in solref),
        solimp=" ".join(f"{v:g}" for v in solimp),
        integrator=integrator,
        timestep=f"{timestep:g}",
        iterations=SOLVER_ITERATIONS,
    )
    if params.legs is None:
        return _HEADER_MASSLESS.format(
            leg_mass=f"{leg_mass:g}",
            scale=f"{INVWEIGHT_SCALE:g}",
            gravcomp="on" if leg_gravcomp else "off",
            **common,
        )
    stroke = stroke_range(params)
    return _HEADER_PHYSICAL.format(
        legs=_describe_legs(params.legs),
        ctrlrange=None if ctrlrange is None else tuple(ctrlrange),
        l_min="-inf" if stroke is None else f"{stroke[0]:g}",
        l_max="inf" if stroke is None else f"{stroke[1]:g}",
        **common,
    )


def _set_options(opt: Any, params: Params, integrator: str, timestep: float) -> None:
    """Physics options: the integrator, the Newton solver at a fixed iteration count, gravity,
    no contacts."""
    opt.timestep = timestep
    opt.integrator = _INTEGRATORS[integrator.lower()]
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    # tolerance 0: always run `iterations` Newton steps. With tolerance 1e-12 (or 1e-15) Newton
    # stopped after 1-3 steps with up to 6e-7 relative error; 5 steps reach the floor.
    opt.iterations = SOLVER_ITERATIONS
    opt.tolerance = 0.0
    opt.ls_iterations = 50
    opt.gravity = [0.0, 0.0, -params.g]
    # nothing in the mechanism collides (legs pass through each other's visuals); skip contacts
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


class _Look:
    """The default classes (``"visual"`` geoms: never collide, no mass; ``"marker"`` sites),
    whether visual geoms are added at all, and the length (m) of the cylinder and rod meshes."""

    def __init__(self, spec: mujoco.MjSpec, visual: bool, length: float) -> None:
        self.visual = visual
        self.length = length
        self.vis = spec.add_default("visual", spec.default)
        self.vis.geom.contype = 0
        self.vis.geom.conaffinity = 0
        self.vis.geom.group = 2
        self.vis.geom.density = 0.0
        self.vis.geom.type = mujoco.mjtGeom.mjGEOM_MESH
        self.marker = spec.add_default("marker", spec.default)
        self.marker.site.group = 4
        self.marker.site.size = [0.01, 0.0, 0.0]
        self.marker.site.rgba = [1.0, 0.3, 0.1, 1.0]


def _add_assets(spec: mujoco.MjSpec, params: Params, visual_length: float) -> None:
    """Materials and the visual meshes (in-memory STL assets scaled to ``params``)."""
    spec.add_material(name="base_mat", rgba=[0.35, 0.37, 0.40, 1.0])
    spec.add_material(name="platform_mat", rgba=[0.20, 0.45, 0.80, 1.0])
    spec.add_material(name="cylinder_mat", rgba=[0.55, 0.55, 0.58, 1.0])
    spec.add_material(name="rod_mat", rgba=[0.85, 0.85, 0.88, 1.0])
    spec.add_material(name="joint_mat", rgba=[0.90, 0.55, 0.15, 1.0])
    spec.add_mesh(
        name="base_plate",
        file=_MESH_FILES["base_plate"],
        scale=[params.R, params.R, _PLATE_THICKNESS],
    )
    spec.add_mesh(
        name="platform_plate",
        file=_MESH_FILES["platform_plate"],
        scale=[1.15 * params.r, 1.15 * params.r, _PLATE_THICKNESS],
    )
    for name, radius in (("leg_cylinder", _CYL_RADIUS), ("leg_rod", _ROD_RADIUS)):
        spec.add_mesh(
            name=name, file=_MESH_FILES["leg_cylinder"], scale=[radius, radius, visual_length]
        )
    spec.assets = visual_meshes()


def _add_leg(
    spec: mujoco.MjSpec,
    base: Any,
    i: int,
    geo: dict[str, np.ndarray],
    look: _Look,
    *,
    params: Params,
    inertials: tuple[dict[str, Any], dict[str, Any]],
    gravcomp: float,
) -> tuple[Any, np.ndarray]:
    """Leg i (0-based): the hinged cylinder at P_i and the sliding rod; returns the rod body
    and its frame (base frame, z along the leg)."""
    k = i + 1
    beta0 = float(geo["beta"][i])
    l0 = float(geo["length"][i])
    frame = _rot_z(float(kin.LEG_ANGLES[i])) @ _rot_y(beta0)
    cyl_inertial, rod_inertial = inertials
    base.add_site(name=f"base_p{k}", default=look.marker, pos=geo["base"][i].tolist())
    cyl = spec.worldbody.add_body(
        name=f"leg{k}_cylinder",
        pos=geo["base"][i].tolist(),
        quat=quat_from_matrix(frame).tolist(),
        gravcomp=gravcomp,
        explicitinertial=True,
        **cyl_inertial,
    )
    cyl.add_joint(
        name=f"leg{k}_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 1.0, 0.0], ref=beta0
    )
    if look.visual:
        cyl.add_geom(
            name=f"leg{k}_cylinder",
            default=look.vis,
            meshname="leg_cylinder",
            material="cylinder_mat",
        )
        cyl.add_geom(
            name=f"leg{k}_revolute",
            default=look.vis,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            material="joint_mat",
            size=[0.8 * _JOINT_RADIUS, 1.3 * _JOINT_RADIUS, 0.0],
            quat=quat_from_matrix(np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])).tolist(),
        )
    rod = cyl.add_body(
        name=f"leg{k}_rod",
        pos=[0.0, 0.0, l0],
        gravcomp=gravcomp,
        explicitinertial=True,
        **rod_inertial,
    )
    slide = rod.add_joint(
        name=f"leg{k}_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 0.0, 1.0], ref=l0
    )
    stroke = stroke_range(params)
    if stroke is not None:
        slide.range = list(stroke)
        slide.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    if look.visual:
        rod.add_geom(
            name=f"leg{k}_rod",
            default=look.vis,
            meshname="leg_rod",
            material="rod_mat",
            pos=[0.0, 0.0, -look.length],
        )
    rod.add_site(name=f"leg{k}_tip", default=look.marker)
    return rod, frame


def _add_platform(
    rod1: Any,
    frame1: np.ndarray,
    params: Params,
    geo: dict[str, np.ndarray],
    look: _Look,
    height: float,
) -> None:
    """The platform, a child of leg 1's rod through the ball joint at B_1, its origin at C."""
    c_home = np.array([0.0, 0.0, height])
    platform = rod1.add_body(
        name="platform",
        pos=(frame1.T @ (c_home - geo["tips"][0])).tolist(),
        quat=quat_from_matrix(frame1.T).tolist(),
        mass=params.m_p,
        ipos=[0.0, 0.0, 0.0],
        inertia=[params.Ixx, params.Iyy, params.Izz],
        explicitinertial=True,
    )
    platform.add_joint(
        name="platform_ball", type=mujoco.mjtJoint.mjJNT_BALL, pos=[params.r, 0.0, 0.0]
    )
    if look.visual:
        platform.add_geom(
            name="platform_plate",
            default=look.vis,
            meshname="platform_plate",
            material="platform_mat",
        )
    platform.add_site(name="platform_center", default=look.marker)
    for i in range(3):
        k = i + 1
        b_i = (params.r * geo["radial"][i]).tolist()
        platform.add_site(name=f"platform_b{k}", default=look.marker, pos=b_i)
        if look.visual:
            platform.add_geom(
                name=f"platform_ball{k}",
                default=look.vis,
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                material="joint_mat",
                size=[_JOINT_RADIUS, 0.0, 0.0],
                pos=b_i,
            )


def _add_home(
    spec: mujoco.MjSpec, params: Params, geo: dict[str, np.ndarray], height: float
) -> None:
    """The ``home`` keyframe: the reference configuration, ctrl = the static leg forces holding
    the level platform; and the exact home height (m) as the numeric ``rps3_home_height``."""
    f_home = hold_forces(params, height)
    # qpos order is MuJoCo's depth-first tree order: leg1 hinge, leg1 slide, platform ball (4),
    # leg2 hinge, leg2 slide, leg3 hinge, leg3 slide
    leg_q = [[float(geo["beta"][i]), float(geo["length"][i])] for i in range(3)]
    qpos_home = leg_q[0] + [1.0, 0.0, 0.0, 0.0] + leg_q[1] + leg_q[2]
    # exact home height for load(), which re-derives the full-precision geometry (the XML keeps
    # 6 significant digits)
    spec.add_numeric(name="rps3_home_height", data=[float(height)])
    spec.add_key(name="home", qpos=qpos_home, ctrl=[float(f) for f in f_home])


def _add_loops_and_actuators(
    spec: mujoco.MjSpec,
    solref: tuple[float, float],
    solimp: tuple[float, float, float, float, float],
    ctrlrange: tuple[float, float] | None,
    actuator_tau: float | None = None,
) -> None:
    """The loop closures (connect leg 2 and 3 tips to the platform) and the three leg motors
    (with MuJoCo's first-order actuator dynamics when ``actuator_tau`` (s) is given)."""
    for k in (2, 3):
        spec.add_equality(
            name=f"loop{k}",
            type=mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=f"leg{k}_tip",
            name2=f"platform_b{k}",
            solref=list(solref),
            solimp=list(solimp),
        )
    for k in (1, 2, 3):
        act = spec.add_actuator(
            name=f"leg{k}", target=f"leg{k}_slide", trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        act.set_to_motor()
        act.gear = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        if actuator_tau is not None:
            act.dyntype = mujoco.mjtDyn.mjDYN_FILTER
            act.dynprm = [float(actuator_tau)] + [0.0] * 9
        if ctrlrange is not None:
            act.ctrlrange = list(ctrlrange)
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE


def stiffen_loops(model: mujoco.MjModel, scale: float = INVWEIGHT_SCALE) -> mujoco.MjModel:
    """Rescale the compiled constraint weighting so the loops behave rigidly (in place).

    MuJoCo regularises each constraint row by ``R = (1 - d)/d * A_approx`` with ``A_approx`` of a
    ``connect`` equal to the sum of ``body_invweight0[:, 0]`` of its two bodies. A 1e-8 kg leg
    (:data:`LEG_MASS`) has an inverse weight ~1e9 times the platform's, making the loops soft. This sets the
    translational and rotational inverse weights of every moving body to ``scale`` times the
    platform's compiled values. It changes only the constraint regularisation, not masses.

    Args:
        model: a compiled rps3 model (body ``platform`` must exist).
        scale: multiple of the platform's weights (> 0).

    Returns:
        The same ``model`` (for chaining).
    """
    if not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(f"scale must be positive and finite, got {scale!r}")
    pid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    if pid < 0:
        raise ValueError("model has no body named 'platform'; is it an rps3 model?")
    ref = model.body_invweight0[pid].copy()
    model.body_invweight0[1:] = scale * ref
    return model


def build(
    params: Params = Params(),
    *,
    leg_mass: float = LEG_MASS,
    invweight_scale: float | None = INVWEIGHT_SCALE,
    **kwargs: Any,
) -> mujoco.MjModel:
    """Build and compile the 3-RPS model, with the loop stiffening applied.

    Args:
        params: geometry and platform inertia.
        leg_mass: mass of each leg (kg); default :data:`LEG_MASS` (paper's massless legs).
        invweight_scale: passed to :func:`stiffen_loops`; ``None`` keeps MuJoCo's default
            weighting (what a bare XML load gives).
        **kwargs: further keyword options of :func:`build_spec`.

    Returns:
        The compiled :class:`mujoco.MjModel`.
    """
    model = build_spec(params, leg_mass=leg_mass, **kwargs).compile()
    if invweight_scale is not None:
        stiffen_loops(model, invweight_scale)
    return model


def to_xml(params: Params = Params(), **kwargs: Any) -> str:
    """The MJCF text of :func:`build_spec` (what ``models/rps3_massless.xml`` holds for
    ``Params()``; see :func:`model_xml` for every generated file)."""
    spec = build_spec(params, **kwargs)
    spec.compile()  # to_xml requires a compiled spec
    return spec.to_xml()


#: The generated mechanism files of ``models/`` (see :func:`model_xml`).
MODEL_FILES: tuple[str, ...] = ("rps3.xml", "rps3_massless.xml")


def model_xml(name: str) -> str:
    """The MJCF text of a generated mechanism file of ``models/`` (``validate/make_models.py``
    writes it, a test checks the committed file equals it).

    ``rps3_massless.xml``: :func:`to_xml` of ``Params()`` (the paper's massless legs; needs
    :func:`rps3_mj.mj.loader.load`). ``rps3.xml``: the public mechanism file, physical legs
    (:func:`physical_params`, actuators limited to :data:`PHYSICAL_CTRLRANGE`); works bare.
    """
    if name == "rps3_massless.xml":
        return to_xml(Params())
    if name == "rps3.xml":
        return to_xml(physical_params(), ctrlrange=PHYSICAL_CTRLRANGE)
    raise ValueError(f"no generated model file {name!r}; files: {', '.join(MODEL_FILES)}")
