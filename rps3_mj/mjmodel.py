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
With near-massless legs that weight is huge and the loops become rubber. :func:`build` and
:func:`load` therefore rescale ``body_invweight0`` after compiling (see :func:`stiffen_loops`);
a bare ``MjModel.from_xml_path`` (e.g. MuJoCo's viewer) does not.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from rps3_mj import kinematics as kin
from rps3_mj.errors import WorkspaceError
from rps3_mj.params import Params

__all__ = [
    "HOME_HEIGHT",
    "LEG_MASS",
    "INVWEIGHT_SCALE",
    "JOINT_NAMES",
    "ACTUATOR_NAMES",
    "MODEL_DIR",
    "build_spec",
    "build",
    "to_xml",
    "load",
    "stiffen_loops",
    "visual_meshes",
    "home_pose",
    "set_state",
    "leg_state",
    "platform_pose",
    "loop_violation",
    "apply_leg_forces",
    "slide_accelerations",
    "rigid_slide_accelerations",
    "inverse_leg_forces",
    "site_positions",
    "quat_from_matrix",
    "params_from_model",
    "mj_natural_complement",
    "SOLVER_ITERATIONS",
    "TIMESTEP",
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

#: ``body_invweight0`` of every body after :func:`stiffen_loops`, as a multiple of the platform's
#: compiled value. Measured (validate/model_vs_mujoco.py, "constraint weighting"): the gap between
#: ``mj_forward`` and the rigid model falls ~10x per decade of the scale until the leg-inertia
#: floor, reached at 1e-6 for 1e-8 kg legs (7.5e-10 relative); smaller values gain nothing.
INVWEIGHT_SCALE: float = 1e-6

JOINT_NAMES: tuple[str, ...] = (
    "leg1_hinge", "leg1_slide", "leg2_hinge", "leg2_slide", "leg3_hinge", "leg3_slide",
    "platform_ball")
ACTUATOR_NAMES: tuple[str, ...] = ("leg1", "leg2", "leg3")

#: The repository's ``models/`` folder (holds rps3.xml, scene.xml, assets/); the environment
#: variable ``RPS3_MODELS`` overrides it (e.g. for a non-editable install, which does not carry
#: ``models/``).
MODEL_DIR: Path = Path(os.environ.get("RPS3_MODELS",
                                      Path(__file__).resolve().parent.parent / "models"))

# Solver / integrator settings (justified in models/README.md and the XML header comment).
TIMESTEP: float = 1e-3
SOLVER_ITERATIONS: int = 6
EQ_SOLREF: tuple[float, float] = (0.002, 1.0)
EQ_SOLIMP: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)

# Visual sizes (m); visual only, they do not enter the dynamics.
_PLATE_THICKNESS = 0.02
_CYL_RADIUS = 0.025
_ROD_RADIUS = 0.014
_JOINT_RADIUS = 0.03
_MESH_FILES = {"base_plate": "base_plate.stl", "platform_plate": "platform_plate.stl",
               "leg_cylinder": "leg_cylinder.stl"}

_HEADER = """
rps3_mj: 3-RPS parallel manipulator (Shahidi et al. 2017), generated by
validate/make_models.py from rps3_mj.mjmodel.build_spec(Params()). Do not edit by hand;
models/README.md says how every number was derived and measured.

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
- NOT expressible in MJCF: rps3_mj.mjmodel.load() rescales body_invweight0 of every body to
  {scale} x the platform's value after compiling, and restores the full-precision geometry
  (this file keeps 6 digits). Loaded bare (e.g. in MuJoCo's viewer) the near-massless legs make
  the loops rubber: off the home equilibrium forces, legs 2 and 3 come off the platform.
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


def home_pose(params: Params = Params(), height: float = HOME_HEIGHT) -> np.ndarray:
    """The level home pose ``q = [0, 0, height, 0, 0, 0]`` (m, rad)."""
    return np.array([0.0, 0.0, float(height), 0.0, 0.0, 0.0])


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
    for key, mesh in (("base_plate", base), ("platform_plate", platform),
                      ("leg_cylinder", cylinder)):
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


def build_spec(params: Params = Params(), *, leg_mass: float = LEG_MASS,
               leg_gravcomp: bool = True, height: float = HOME_HEIGHT,
               integrator: str = "RK4", timestep: float = TIMESTEP,
               solref: tuple[float, float] = EQ_SOLREF,
               solimp: tuple[float, float, float, float, float] = EQ_SOLIMP,
               ctrlrange: tuple[float, float] | None = None,
               visual: bool = True) -> mujoco.MjSpec:
    """Build the 3-RPS mechanism as an :class:`mujoco.MjSpec` (not compiled).

    Args:
        params: geometry and platform inertia (Table 1; SI units).
        leg_mass: mass of each leg (kg), half in the cylinder (hinge body), half in the rod (slide
            body), each a uniform solid cylinder. Must be > 0 (MuJoCo rejects massless bodies
            that carry joints); the default 1e-6 kg is the paper's massless-leg configuration.
        leg_gravcomp: if True (default) the leg bodies carry ``gravcomp="1"``, so leg gravity is
            cancelled, as in the paper's model. Set False for physical legs (mass sweep).
        height: platform height Zc (m) of the reference configuration ``qpos0`` and the ``home``
            keyframe (level platform).
        integrator: ``"RK4"`` (default), ``"Euler"``, ``"implicit"`` or ``"implicitfast"``.
        timestep: integration step (s).
        solref, solimp: of the two loop-closure ``connect`` constraints.
        ctrlrange: optional symmetric or asymmetric leg-force limits (N); default unlimited.
        visual: include the visual meshes (as in-memory assets) and joint spheres.

    Returns:
        The spec; ``spec.compile()`` gives a model with the DEFAULT constraint weighting: use
        :func:`build` (or apply :func:`stiffen_loops`) for the massless-leg accuracy.
    """
    if not (isinstance(leg_mass, (int, float)) and math.isfinite(leg_mass) and leg_mass > 0.0):
        raise ValueError(f"leg_mass must be positive and finite (kg), got {leg_mass!r}")
    if not (math.isfinite(height) and height > 0.0):
        raise ValueError(f"height must be positive and finite (m), got {height!r}")
    if not (math.isfinite(timestep) and timestep > 0.0):
        raise ValueError(f"timestep must be positive and finite (s), got {timestep!r}")
    integrators = {"euler": mujoco.mjtIntegrator.mjINT_EULER,
                   "rk4": mujoco.mjtIntegrator.mjINT_RK4,
                   "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
                   "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
    if integrator.lower() not in integrators:
        raise ValueError(f"integrator must be one of {sorted(integrators)}, got {integrator!r}")

    geo = _home_geometry(params, height)
    spec = mujoco.MjSpec()
    spec.modelname = "rps3"
    spec.comment = _HEADER.format(zc=height, solref=" ".join(f"{v:g}" for v in solref),
                                  solimp=" ".join(f"{v:g}" for v in solimp),
                                  leg_mass=f"{leg_mass:g}", scale=f"{INVWEIGHT_SCALE:g}",
                                  integrator=integrator, timestep=f"{timestep:g}",
                                  iterations=SOLVER_ITERATIONS,
                                  gravcomp="on" if leg_gravcomp else "off")
    spec.compiler.autolimits = True
    spec.compiler.degree = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.meshdir = "assets"

    opt = spec.option
    opt.timestep = timestep
    opt.integrator = integrators[integrator.lower()]
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    # tolerance 0: always run `iterations` Newton steps. With tolerance 1e-12 (or 1e-15) Newton
    # stopped after 1-3 steps with up to 6e-7 relative error; 5 steps reach the floor.
    opt.iterations = SOLVER_ITERATIONS
    opt.tolerance = 0.0
    opt.ls_iterations = 50
    opt.gravity = [0.0, 0.0, -params.g]
    # nothing in the mechanism collides (legs pass through each other's visuals); skip contacts
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)

    # default classes: "visual" geoms (never collide, no mass), "joint_site" markers
    vis = spec.add_default("visual", spec.default)
    vis.geom.contype = 0
    vis.geom.conaffinity = 0
    vis.geom.group = 2
    vis.geom.density = 0.0
    vis.geom.type = mujoco.mjtGeom.mjGEOM_MESH
    marker = spec.add_default("marker", spec.default)
    marker.site.group = 4
    marker.site.size = [0.01, 0.0, 0.0]
    marker.site.rgba = [1.0, 0.3, 0.1, 1.0]

    if visual:
        spec.add_material(name="base_mat", rgba=[0.35, 0.37, 0.40, 1.0])
        spec.add_material(name="platform_mat", rgba=[0.20, 0.45, 0.80, 1.0])
        spec.add_material(name="cylinder_mat", rgba=[0.55, 0.55, 0.58, 1.0])
        spec.add_material(name="rod_mat", rgba=[0.85, 0.85, 0.88, 1.0])
        spec.add_material(name="joint_mat", rgba=[0.90, 0.55, 0.15, 1.0])
        spec.add_mesh(name="base_plate", file=_MESH_FILES["base_plate"],
                      scale=[params.R, params.R, _PLATE_THICKNESS])
        spec.add_mesh(name="platform_plate", file=_MESH_FILES["platform_plate"],
                      scale=[1.15 * params.r, 1.15 * params.r, _PLATE_THICKNESS])
        # cylinder and rod are each 0.6 x the home leg length: they overlap (the leg looks
        # continuous) for leg lengths up to 1.2 x the home length
        visual_length = 0.6 * float(geo["length"][0])
        spec.add_mesh(name="leg_cylinder", file=_MESH_FILES["leg_cylinder"],
                      scale=[_CYL_RADIUS, _CYL_RADIUS, visual_length])
        spec.add_mesh(name="leg_rod", file=_MESH_FILES["leg_cylinder"],
                      scale=[_ROD_RADIUS, _ROD_RADIUS, visual_length])
        spec.assets = visual_meshes()

    world = spec.worldbody
    base = world.add_body(name="base")
    if visual:
        base.add_geom(name="base_plate", default=vis, meshname="base_plate",
                      material="base_mat", pos=[0.0, 0.0, -0.5 * _PLATE_THICKNESS])

    half = 0.5 * leg_mass
    visual_length = 0.6 * float(geo["length"][0])
    rods = []
    for i in range(3):
        k = i + 1
        a = float(kin.LEG_ANGLES[i])
        beta0 = float(geo["beta"][i])
        l0 = float(geo["length"][i])
        frame = _rot_z(a) @ _rot_y(beta0)
        base.add_site(name=f"base_p{k}", default=marker, pos=geo["base"][i].tolist())
        cyl = world.add_body(name=f"leg{k}_cylinder", pos=geo["base"][i].tolist(),
                             quat=quat_from_matrix(frame).tolist(), gravcomp=1.0 if leg_gravcomp else 0.0,
                             mass=half, ipos=[0.0, 0.0, 0.5 * visual_length],
                             inertia=_leg_inertia(half, visual_length, _CYL_RADIUS),
                             explicitinertial=True)
        cyl.add_joint(name=f"leg{k}_hinge", type=mujoco.mjtJoint.mjJNT_HINGE,
                      axis=[0.0, 1.0, 0.0], ref=beta0)
        if visual:
            cyl.add_geom(name=f"leg{k}_cylinder", default=vis, meshname="leg_cylinder",
                         material="cylinder_mat")
            cyl.add_geom(name=f"leg{k}_revolute", default=vis,
                         type=mujoco.mjtGeom.mjGEOM_CYLINDER, material="joint_mat",
                         size=[0.8 * _JOINT_RADIUS, 1.3 * _JOINT_RADIUS, 0.0],
                         quat=quat_from_matrix(np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])).tolist())
        rod = cyl.add_body(name=f"leg{k}_rod", pos=[0.0, 0.0, l0],
                           gravcomp=1.0 if leg_gravcomp else 0.0, mass=half,
                           ipos=[0.0, 0.0, -0.5 * visual_length],
                           inertia=_leg_inertia(half, visual_length, _ROD_RADIUS),
                           explicitinertial=True)
        slide = rod.add_joint(name=f"leg{k}_slide", type=mujoco.mjtJoint.mjJNT_SLIDE,
                              axis=[0.0, 0.0, 1.0], ref=l0)
        if params.l_min is not None and params.l_max is not None:
            slide.range = [params.l_min, params.l_max]
            slide.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        if visual:
            rod.add_geom(name=f"leg{k}_rod", default=vis, meshname="leg_rod",
                         material="rod_mat", pos=[0.0, 0.0, -visual_length])
        rod.add_site(name=f"leg{k}_tip", default=marker)
        rods.append((rod, frame))

    rod1, frame1 = rods[0]
    c_home = np.array([0.0, 0.0, height])
    platform = rod1.add_body(name="platform",
                             pos=(frame1.T @ (c_home - geo["tips"][0])).tolist(),
                             quat=quat_from_matrix(frame1.T).tolist(), mass=params.m_p,
                             ipos=[0.0, 0.0, 0.0],
                             inertia=[params.Ixx, params.Iyy, params.Izz], explicitinertial=True)
    platform.add_joint(name="platform_ball", type=mujoco.mjtJoint.mjJNT_BALL,
                       pos=[params.r, 0.0, 0.0])
    if visual:
        platform.add_geom(name="platform_plate", default=vis, meshname="platform_plate",
                          material="platform_mat")
    platform.add_site(name="platform_center", default=marker)
    for i in range(3):
        k = i + 1
        b_i = (params.r * geo["radial"][i]).tolist()
        platform.add_site(name=f"platform_b{k}", default=marker, pos=b_i)
        if visual:
            platform.add_geom(name=f"platform_ball{k}", default=vis,
                              type=mujoco.mjtGeom.mjGEOM_SPHERE, material="joint_mat",
                              size=[_JOINT_RADIUS, 0.0, 0.0], pos=b_i)

    for k in (2, 3):
        spec.add_equality(name=f"loop{k}", type=mujoco.mjtEq.mjEQ_CONNECT,
                          objtype=mujoco.mjtObj.mjOBJ_SITE, name1=f"leg{k}_tip",
                          name2=f"platform_b{k}", solref=list(solref), solimp=list(solimp))

    for k in (1, 2, 3):
        act = spec.add_actuator(name=f"leg{k}", target=f"leg{k}_slide",
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.gear = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        if ctrlrange is not None:
            act.ctrlrange = list(ctrlrange)
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE

    # home: the reference configuration; ctrl = static leg forces holding the level platform
    # (by symmetry F_i = m_p g l / (3 Zc), the revolute reactions vanish)
    f_home = params.m_p * params.g * float(geo["length"][0]) / (3.0 * height)
    # qpos order is MuJoCo's depth-first tree order: leg1 hinge, leg1 slide, platform ball (4),
    # leg2 hinge, leg2 slide, leg3 hinge, leg3 slide
    legs = [[float(geo["beta"][i]), float(geo["length"][i])] for i in range(3)]
    qpos_home = legs[0] + [1.0, 0.0, 0.0, 0.0] + legs[1] + legs[2]
    # exact home height for load(), which re-derives the full-precision geometry (the XML keeps
    # 6 significant digits)
    spec.add_numeric(name="rps3_home_height", data=[float(height)])
    spec.add_key(name="home", qpos=qpos_home, ctrl=[f_home] * 3)
    return spec


def stiffen_loops(model: mujoco.MjModel, scale: float = INVWEIGHT_SCALE) -> mujoco.MjModel:
    """Rescale the compiled constraint weighting so the loops behave rigidly (in place).

    MuJoCo regularises each constraint row by ``R = (1 - d)/d * A_approx`` with ``A_approx`` of a
    ``connect`` equal to the sum of ``body_invweight0[:, 0]`` of its two bodies. A 1e-6 kg leg has
    an inverse weight ~1e6 times the platform's, making the loops soft. This sets the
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


def build(params: Params = Params(), *, leg_mass: float = LEG_MASS,
          invweight_scale: float | None = INVWEIGHT_SCALE, **kwargs: Any) -> mujoco.MjModel:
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
    """The MJCF text of :func:`build_spec` (what ``models/rps3.xml`` holds for ``Params()``)."""
    spec = build_spec(params, **kwargs)
    spec.compile()  # to_xml requires a compiled spec
    return spec.to_xml()


def _snap_geometry(model: mujoco.MjModel) -> None:
    """Restore the full-precision mechanism geometry of an rps3 model loaded from XML (in place).

    MuJoCo writes MJCF numbers with 6 significant digits; ``sqrt(3)`` in the 120-degree leg
    positions and the home leg inclination need 16. The loop gaps this leaves (~2e-7 m at
    analytic poses) are pulled shut by the 2 ms constraint stabilisation, which shifts
    instantaneous accelerations by several percent. The exact values follow from numbers the
    XML does hold exactly (R, r, inertia, leg mass, the numeric ``rps3_home_height``): rebuild the
    mechanism at full precision and copy positions, orientations and joint references by name.
    """
    ix = _Index(model)
    hid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "rps3_home_height")
    if hid < 0:
        raise ValueError("model has no numeric 'rps3_home_height'; regenerate it with "
                         "validate/make_models.py")
    height = float(model.numeric_data[model.numeric_adr[hid]])
    cyl = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "leg1_cylinder")
    leg_mass = 2.0 * float(model.body_mass[cyl])
    exact = build(params_from_model(model), leg_mass=leg_mass, height=height,
                  leg_gravcomp=bool(model.body_gravcomp[cyl] > 0), visual=False,
                  invweight_scale=None)
    del ix

    def pairs(kind: Any, count: int) -> list[tuple[int, int]]:
        out = []
        for i in range(count):
            name = mujoco.mj_id2name(exact, kind, i)
            if name:
                j = mujoco.mj_name2id(model, kind, name)
                if j < 0:
                    raise ValueError(f"model lacks {name!r} of the rps3 mechanism")
                out.append((i, j))
        return out

    for i, j in pairs(mujoco.mjtObj.mjOBJ_BODY, exact.nbody):
        for field in ("body_pos", "body_quat", "body_ipos", "body_iquat", "body_inertia"):
            getattr(model, field)[j] = getattr(exact, field)[i]
    for i, j in pairs(mujoco.mjtObj.mjOBJ_SITE, exact.nsite):
        model.site_pos[j] = exact.site_pos[i]
        model.site_quat[j] = exact.site_quat[i]
    for i, j in pairs(mujoco.mjtObj.mjOBJ_JOINT, exact.njnt):
        model.jnt_pos[j] = exact.jnt_pos[i]
        model.jnt_axis[j] = exact.jnt_axis[i]
        n = {0: 7, 1: 4}.get(int(exact.jnt_type[i]), 1)
        a, b = exact.jnt_qposadr[i], model.jnt_qposadr[j]
        model.qpos0[b:b + n] = exact.qpos0[a:a + n]
        model.qpos_spring[b:b + n] = exact.qpos_spring[a:a + n]
    for i, j in pairs(mujoco.mjtObj.mjOBJ_KEY, exact.nkey):
        model.key_qpos[j] = exact.key_qpos[i]
        model.key_ctrl[j] = exact.key_ctrl[i]
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)  # derived constants (invweight0, ...) at the exact qpos0


def load(path: str | os.PathLike[str] = MODEL_DIR / "scene.xml", *,
         invweight_scale: float = INVWEIGHT_SCALE) -> mujoco.MjModel:
    """Load an rps3 MJCF file (``rps3.xml`` or a scene including it) with what MJCF cannot hold.

    Applies, in order: the full-precision geometry (the XML keeps 6 significant digits, see
    :func:`_snap_geometry`) and the loop stiffening :func:`stiffen_loops`. The result equals
    :func:`build` for the same parameters in every quantity the dynamics uses.

    Args:
        path: the XML file; default the repository's ``models/scene.xml``.
        invweight_scale: see :func:`stiffen_loops`.

    Raises:
        FileNotFoundError: ``path`` does not exist (the message says where models/ is looked
            for and how to point elsewhere).
    """
    if not Path(path).is_file():
        raise FileNotFoundError(
            f"MJCF file {os.fspath(path)!r} not found. rps3_mj reads models/ from the repository "
            f"checkout (install it with `pip install -e .` from a clone) or from the folder "
            f"named by the environment variable RPS3_MODELS")
    model = mujoco.MjModel.from_xml_path(os.fspath(path))
    _snap_geometry(model)
    return stiffen_loops(model, invweight_scale)


# ----------------------------------------------------------------------------------------------
# addressing

class _Index:
    """qpos/qvel addresses and ids of the named rps3 elements in one model."""

    def __init__(self, model: mujoco.MjModel) -> None:
        def joint(name: str) -> Any:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ValueError(f"model has no joint named {name!r}; is it an rps3 model?")
            return jid

        def obj(kind: Any, name: str) -> int:
            oid = mujoco.mj_name2id(model, kind, name)
            if oid < 0:
                raise ValueError(f"model has no {kind.name[6:].lower()} named {name!r}")
            return oid

        hinge = [joint(f"leg{k}_hinge") for k in (1, 2, 3)]
        slide = [joint(f"leg{k}_slide") for k in (1, 2, 3)]
        ball = joint("platform_ball")
        self.hinge_qpos = model.jnt_qposadr[hinge].copy()
        self.hinge_dof = model.jnt_dofadr[hinge].copy()
        self.slide_qpos = model.jnt_qposadr[slide].copy()
        self.slide_dof = model.jnt_dofadr[slide].copy()
        self.ball_qpos = int(model.jnt_qposadr[ball])
        self.ball_dof = int(model.jnt_dofadr[ball])
        self.hinge_jnt = hinge
        self.platform = obj(mujoco.mjtObj.mjOBJ_BODY, "platform")
        self.rod1 = obj(mujoco.mjtObj.mjOBJ_BODY, "leg1_rod")
        self.actuators = [obj(mujoco.mjtObj.mjOBJ_ACTUATOR, f"leg{k}") for k in (1, 2, 3)]
        self.tip_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"leg{k}_tip") for k in (1, 2, 3)]
        self.ball_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"platform_b{k}") for k in (1, 2, 3)]
        self.base_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"base_p{k}") for k in (1, 2, 3)]


def params_from_model(model: mujoco.MjModel) -> Params:
    """The :class:`Params` a compiled rps3 model embodies (R, r, m_p, inertia, g).

    R and r are read from the sites ``base_p1`` and ``platform_b1``, the platform inertia from
    body ``platform`` (whose inertial frame must be its body frame), g from ``opt.gravity``.
    Stroke limits are not recovered.
    """
    ix = _Index(model)
    R = float(np.linalg.norm(model.site_pos[ix.base_sites[0]]))
    r = float(np.linalg.norm(model.site_pos[ix.ball_sites[0]]))
    inertia = model.body_inertia[ix.platform]
    if not np.allclose(model.body_iquat[ix.platform], [1.0, 0.0, 0.0, 0.0], atol=1e-12):
        raise ValueError("body 'platform' has a rotated inertial frame; pass params explicitly")
    return Params(R=R, r=r, m_p=float(model.body_mass[ix.platform]), Ixx=float(inertia[0]),
                  Iyy=float(inertia[1]), Izz=float(inertia[2]), g=float(-model.opt.gravity[2]))


def _vector(value: Any, n: int, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


# ----------------------------------------------------------------------------------------------
# state mapping

def set_state(model: mujoco.MjModel, data: mujoco.MjData, q: Any, S: Any, *,
              params: Params | None = None, manifold_tol: float = 1e-8,
              assembly_tol: float = 1e-6) -> None:
    """Write the constraint-consistent joint state of a platform pose and leg rates.

    Sets ``qpos`` (hinge inclinations, slide lengths, ball quaternion ``[w, x, y, z]``) and
    ``qvel`` (hinge rates, ``S``, the ball's relative angular velocity in the platform frame)
    from the pose and ``q_dot = N(q) S``, then runs ``mj_forward``. ``data.ctrl`` is left as is.

    Args:
        model, data: an rps3 model (from :func:`build` or :func:`load`) and its data.
        q: (6,) platform pose [Xc, Yc, Zc (m), phi, theta, psi (rad)] in the base frame, on the
            constraint manifold (e.g. ``kinematics.full_pose(x, params)``).
        S: (3,) leg extension rates l_dot (m/s).
        params: the parameters q refers to; default :func:`params_from_model`.
        manifold_tol: largest accepted distance of a ball joint B_i from its leg plane (m).
        assembly_tol: largest accepted loop-closure gap of the written MuJoCo state (m); a larger
            gap means the model's geometry does not match ``params``.

    Raises:
        ValueError: wrong shapes, non-finite values, or not an rps3 model.
        WorkspaceError: q off the constraint manifold or outside the workspace, or a pose the
            model cannot assemble.
        SingularityError: q at a (near) singularity of the inverse Jacobian.
    """

    qa = _vector(q, 6, "q")
    Sa = _vector(S, 3, "S")
    p = params_from_model(model) if params is None else params
    ix = _Index(model)
    kin.check_workspace(qa, p, manifold_tol=manifold_tol)
    qd = kin.natural_complement(qa, p) @ Sa
    B = kin.ball_positions(qa, p)
    Bd = kin.ball_velocities(qa, qd, p)
    L = B - kin.base_points(p)
    length = np.linalg.norm(L, axis=1)
    n = L / length[:, None]
    radial = np.column_stack([np.cos(kin.LEG_ANGLES), np.sin(kin.LEG_ANGLES), np.zeros(3)])
    beta = np.arctan2(np.sum(n * radial, axis=1), n[:, 2])
    e_beta = np.cos(beta)[:, None] * radial - np.sin(beta)[:, None] * np.array([0.0, 0.0, 1.0])
    beta_dot = np.sum(Bd * e_beta, axis=1) / length

    data.qpos[ix.hinge_qpos] = beta
    data.qpos[ix.slide_qpos] = length
    data.qpos[ix.ball_qpos:ix.ball_qpos + 4] = [1.0, 0.0, 0.0, 0.0]
    data.qvel[:] = 0.0
    mujoco.mj_kinematics(model, data)
    # platform world rotation T = R_rod1 R_bodyquat R_ball  =>  R_ball = (R_rod1 R_bodyquat)^T T
    T = kin.rotation(qa[3:])
    reference = data.xmat[ix.platform].reshape(3, 3)  # platform orientation at identity ball
    quat = quat_from_matrix(reference.T @ T)
    data.qpos[ix.ball_qpos:ix.ball_qpos + 4] = quat
    omega = kin.euler_rate_matrix(qa[3:]) @ qd[3:]
    axis1 = data.xaxis[ix.hinge_jnt[0]].copy()  # world hinge-1 axis (the rod's spin axis)
    data.qvel[ix.hinge_dof] = beta_dot
    data.qvel[ix.slide_dof] = Sa
    data.qvel[ix.ball_dof:ix.ball_dof + 3] = T.T @ (omega - beta_dot[0] * axis1)
    mujoco.mj_forward(model, data)
    gap = loop_violation(model, data)
    centre_gap = float(np.linalg.norm(data.xpos[ix.platform] - qa[:3]))
    if max(float(np.max(gap)), centre_gap) > assembly_tol:
        raise WorkspaceError(
            f"MuJoCo cannot assemble pose q = {qa.tolist()}: loop gaps {gap.tolist()} m and "
            f"platform-centre error {centre_gap:.3g} m exceed assembly_tol = {assembly_tol:g} m; "
            f"do params match the model? (params_from_model gives {params_from_model(model)})",
            quantity="loop gap", value=max(float(np.max(gap)), centre_gap))


def leg_state(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Leg lengths ``l`` (3,) (m) and extension rates ``S`` (3,) (m/s) from qpos/qvel."""
    ix = _Index(model)
    return data.qpos[ix.slide_qpos].copy(), data.qvel[ix.slide_dof].copy()


def platform_pose(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Platform pose and its rate from the current qpos/qvel.

    Recomputes the kinematics (``mj_kinematics``, ``mj_comPos``, ``mj_comVel``), so it is correct
    right after ``mj_step`` (whose ``xpos`` refer to the start of the step).

    Returns:
        ``q`` (6,) [Xc, Yc, Zc (m), phi, theta, psi (rad)] and ``q_dot`` (6,)
        [Xc', Yc', Zc' (m/s), phi', theta', psi' (rad/s)] (Euler-angle rates, not omega).
    """

    ix = _Index(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_comVel(model, data)
    T = data.xmat[ix.platform].reshape(3, 3)
    eul = kin.euler_angles(T)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, ix.platform, vel, 0)
    eul_dot = np.linalg.solve(kin.euler_rate_matrix(eul), vel[:3])
    q = np.concatenate([data.xpos[ix.platform], eul])
    return q, np.concatenate([vel[3:], eul_dot])


def site_positions(model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, np.ndarray]:
    """World positions (m) of the joint sites after ``mj_kinematics``: ``"tip"`` (3, 3) rows
    B_i carried by the legs, ``"ball"`` (3, 3) rows B_i carried by the platform, ``"base"`` (3, 3)
    rows P_i."""
    ix = _Index(model)
    mujoco.mj_kinematics(model, data)
    return {"tip": data.site_xpos[ix.tip_sites].copy(),
            "ball": data.site_xpos[ix.ball_sites].copy(),
            "base": data.site_xpos[ix.base_sites].copy()}


def loop_violation(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(3,) distance (m) between each leg tip and its platform ball site, from the current qpos.

    Leg 1 is joined by the ball joint (exactly 0 up to rounding); legs 2, 3 by the soft
    ``connect`` constraints.
    """
    sites = site_positions(model, data)
    return np.linalg.norm(sites["tip"] - sites["ball"], axis=1)


def apply_leg_forces(model: mujoco.MjModel, data: mujoco.MjData, F: Any) -> None:
    """Set the leg forces ``F`` (3,) (N, > 0 extends the leg) as the actuator controls."""
    ix = _Index(model)
    data.ctrl[ix.actuators] = _vector(F, 3, "F")


def slide_accelerations(model: mujoco.MjModel, data: mujoco.MjData, q: Any, S: Any, F: Any,
                        *, params: Params | None = None) -> np.ndarray:
    """MuJoCo's leg accelerations ``l_ddot`` (3,) (m/s^2) from ``mj_forward`` at (q, S, F).

    Writes the state with :func:`set_state` and the controls with :func:`apply_leg_forces`.
    This is MuJoCo's soft-constraint answer (what ``mj_step`` integrates).
    """
    apply_leg_forces(model, data, F)
    set_state(model, data, q, S, params=params)
    ix = _Index(model)
    return data.qacc[ix.slide_dof].copy()


def _loop_jacobians(model: mujoco.MjModel, data: mujoco.MjData,
                    ix: _Index) -> tuple[np.ndarray, np.ndarray]:
    """Jacobian (6, nv) of the two connect residuals (tip - ball) and its ``J_dot qvel`` (6,)."""
    rows, bias = [], []
    for k in (1, 2):
        jac = []
        jacdot_v = []
        for site in (ix.tip_sites[k], ix.ball_sites[k]):
            body = int(model.site_bodyid[site])
            jp = np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jp, None, site)
            jd = np.zeros((3, model.nv))
            mujoco.mj_jacDot(model, data, jd, None, data.site_xpos[site], body)
            jac.append(jp)
            jacdot_v.append(jd @ data.qvel)
        rows.append(jac[0] - jac[1])
        bias.append(jacdot_v[0] - jacdot_v[1])
    return np.vstack(rows), np.concatenate(bias)


def rigid_slide_accelerations(model: mujoco.MjModel, data: mujoco.MjData, q: Any, S: Any,
                              F: Any, *, params: Params | None = None) -> np.ndarray:
    """Leg accelerations (3,) (m/s^2) of the RIGID loops, from MuJoCo's own quantities.

    Solves ``[M J^T; J 0] [qacc; -lambda] = [tau; -J_dot qvel]`` with MuJoCo's joint-space inertia
    (``mj_fullM``), ``tau = qfrc_actuator + qfrc_passive - qfrc_bias`` (gravcomp is passive) and
    the connect Jacobians from ``mj_jacSite``/``mj_jacDot``. Independent of the constraint
    softness (solref/solimp/invweight), so it separates MuJoCo's rigid-body algorithms from its
    constraint model.
    """
    apply_leg_forces(model, data, F)
    set_state(model, data, q, S, params=params)
    ix = _Index(model)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    J, jdv = _loop_jacobians(model, data, ix)
    tau = data.qfrc_actuator + data.qfrc_passive - data.qfrc_bias
    nc = J.shape[0]
    K = np.block([[M, J.T], [J, np.zeros((nc, nc))]])
    sol = np.linalg.solve(K, np.concatenate([tau, -jdv]))
    return sol[ix.slide_dof].copy()


def inverse_leg_forces(model: mujoco.MjModel, data: mujoco.MjData, q: Any, S: Any,
                       S_dot: Any, *, params: Params | None = None) -> tuple[np.ndarray, float]:
    """Leg forces F (3,) (N) that give leg accelerations ``S_dot``, from ``mj_inverse``.

    The joint accelerations are the rigid-loop ones with slide accelerations ``S_dot``
    (``J qacc = -J_dot qvel``); ``mj_inverse`` with constraints disabled gives the generalised
    forces ``qfrc_inverse``, and ``[A_act; J]^T [F; lambda] = qfrc_inverse`` is solved by least
    squares (``A_act`` selects the slide dofs, gear 1).

    Returns:
        ``F`` and the least-squares residual norm (N or N m), ~0 when MuJoCo agrees that the
        loops transmit the motion with forces along the legs only.
    """
    Sda = _vector(S_dot, 3, "S_dot")
    set_state(model, data, q, S, params=params)
    ix = _Index(model)
    J, jdv = _loop_jacobians(model, data, ix)
    nv = model.nv
    # qacc: slide rows fixed, loop rows satisfied
    sel = np.zeros((3, nv))
    sel[np.arange(3), ix.slide_dof] = 1.0
    A = np.vstack([sel, J])
    qacc = np.linalg.solve(A, np.concatenate([Sda, -jdv]))
    saved = model.opt.disableflags
    try:
        model.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        data.qacc[:] = qacc
        mujoco.mj_inverse(model, data)
        qfrc = data.qfrc_inverse.copy()
    finally:
        model.opt.disableflags = saved
    # mj_inverse puts passive forces (gravcomp) on the left: qfrc_inverse = M a + bias - passive
    sol, *_ = np.linalg.lstsq(A.T, qfrc, rcond=None)
    residual = float(np.linalg.norm(A.T @ sol - qfrc))
    return sol[:3].copy(), residual


def mj_natural_complement(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """MuJoCo's natural orthogonal complement N (6, 3) at the current qpos: ``q_dot = N S``.

    The loop-consistent joint velocities are the null space of the connect Jacobians
    (``mj_jacSite``), parametrised by the slide rates: ``qvel = G S`` with
    ``[A_slide; J] G = [I; 0]``. The platform's world velocity ``[v; omega]`` follows from
    ``mj_jacBody``, and ``q_dot = [v; E^-1 omega]`` (Euler-angle rates). Runs ``mj_kinematics``
    and ``mj_comPos`` on ``data`` (qvel is not used).
    """

    ix = _Index(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    J, _ = _loop_jacobians(model, data, ix)
    sel = np.zeros((3, model.nv))
    sel[np.arange(3), ix.slide_dof] = 1.0
    G = np.linalg.solve(np.vstack([sel, J]), np.vstack([np.eye(3), np.zeros((J.shape[0], 3))]))
    jp = np.zeros((3, model.nv))
    jr = np.zeros((3, model.nv))
    mujoco.mj_jacBody(model, data, jp, jr, ix.platform)
    eul = kin.euler_angles(data.xmat[ix.platform].reshape(3, 3))
    return np.vstack([jp @ G, np.linalg.solve(kin.euler_rate_matrix(eul), jr @ G)])
