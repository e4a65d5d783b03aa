"""Reading and writing the joint state of an rps3 MuJoCo model in the analytic model's terms."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from rps3_mj.errors import WorkspaceError
from rps3_mj.inputs import vector
from rps3_mj.mj.builder import quat_from_matrix
from rps3_mj.mj.index import ModelIndex
from rps3_mj.mj.loader import params_from_model
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params

__all__ = [
    "GHOST_BODY",
    "Ghost",
    "apply_leg_forces",
    "leg_state",
    "loop_violation",
    "new_warnings",
    "platform_pose",
    "set_state",
    "site_positions",
    "task_state_from_frames",
    "task_state_terms",
    "warning_counts",
]

# ----------------------------------------------------------------------------------------------
# state mapping


def set_state(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q: Any,
    S: Any,
    *,
    params: Params | None = None,
    manifold_tol: float = 1e-8,
    assembly_tol: float = 1e-6,
) -> None:
    """Write the constraint-consistent joint state of a platform pose and leg rates.

    Sets ``qpos`` (hinge inclinations, slide lengths, ball quaternion ``[w, x, y, z]``) and
    ``qvel`` (hinge rates, ``S``, the ball's relative angular velocity in the platform frame)
    from the pose and ``q_dot = N(q) S``, then runs ``mj_forward``. ``data.ctrl`` is left as is.

    Args:
        model, data: an rps3 model (from :func:`~rps3_mj.mj.builder.build` or :func:`~rps3_mj.mj.loader.load`) and its data.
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

    qa = vector(q, 6, "q")
    Sa = vector(S, 3, "S")
    p = params_from_model(model) if params is None else params
    ix = ModelIndex.of(model)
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
    data.qpos[ix.ball_qpos : ix.ball_qpos + 4] = [1.0, 0.0, 0.0, 0.0]
    data.qvel[:] = 0.0
    mujoco.mj_kinematics(model, data)
    # platform world rotation T = R_rod1 R_bodyquat R_ball  =>  R_ball = (R_rod1 R_bodyquat)^T T
    T = kin.rotation(qa[3:])
    reference = data.xmat[ix.platform].reshape(3, 3)  # platform orientation at identity ball
    quat = quat_from_matrix(reference.T @ T)
    data.qpos[ix.ball_qpos : ix.ball_qpos + 4] = quat
    omega = kin.euler_rate_matrix(qa[3:]) @ qd[3:]
    axis1 = data.xaxis[ix.hinge_jnt[0]].copy()  # world hinge-1 axis (the rod's spin axis)
    data.qvel[ix.hinge_dof] = beta_dot
    data.qvel[ix.slide_dof] = Sa
    data.qvel[ix.ball_dof : ix.ball_dof + 3] = T.T @ (omega - beta_dot[0] * axis1)
    mujoco.mj_forward(model, data)
    gap = loop_violation(model, data)
    centre_gap = float(np.linalg.norm(data.xpos[ix.platform] - qa[:3]))
    if max(float(np.max(gap)), centre_gap) > assembly_tol:
        raise WorkspaceError(
            f"MuJoCo cannot assemble pose q = {qa.tolist()}: loop gaps {gap.tolist()} m and "
            f"platform-centre error {centre_gap:.3g} m exceed assembly_tol = {assembly_tol:g} m; "
            f"do params match the model? (params_from_model gives {params_from_model(model)})",
            quantity="loop gap",
            value=max(float(np.max(gap)), centre_gap),
        )


def leg_state(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Leg lengths ``l`` (3,) (m) and extension rates ``S`` (3,) (m/s) from qpos/qvel."""
    ix = ModelIndex.of(model)
    return data.qpos[ix.slide_qpos].copy(), data.qvel[ix.slide_dof].copy()


def task_state_terms(
    T02: Any, T12: Any, T22: Any, z: Any, wx: Any, wy: Any, wz: Any, vz: Any
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """The formula of :func:`task_state_from_frames` on its inputs' components: scalars or
    arrays alike (plain numpy here; registered with numba, it is the state read of the
    compiled MuJoCo loop, :mod:`rps3_mj.sim.mujoco_rollout`: one source for both).

    Args:
        T02, T12, T22: entries (0, 2), (1, 2), (2, 2) of the platform rotation T.
        z: platform ``xpos`` z (m).
        wx, wy, wz: world angular velocity (rad/s); vz: z velocity of the body origin (m/s).

    Returns:
        ``(phi, theta, Zc, phi', theta', Zc')`` (rad, rad, m, rad/s, rad/s, m/s).
    """
    phi = np.arctan2(-T12, T22)  # as kinematics.euler_angles
    theta = np.arctan2(T02, np.hypot(T12, T22))
    # E(phi, theta)^-1 omega in closed form (E of eq. 2; tests compare with a solve):
    # psi' = (cos phi w_z - sin phi w_y) / cos theta, theta' = cos phi w_y + sin phi w_z
    cf, sf = np.cos(phi), np.sin(phi)
    psi_dot = (cf * wz - sf * wy) / np.cos(theta)
    return phi, theta, z, wx - np.sin(theta) * psi_dot, cf * wy + sf * wz, vz


def task_state_from_frames(xmat: Any, xpos: Any, vel: Any) -> tuple[np.ndarray, np.ndarray]:
    """Independent coordinates and rates of the platform from its MuJoCo frame, batched.

    Args:
        xmat: (..., 9) platform ``xmat`` (row-major body-to-world rotation T).
        xpos: (..., 3) platform ``xpos`` (m).
        vel: (..., 6) ``mj_objectVelocity`` of the platform body in the world frame
            ([omega (rad/s), v of the body origin (m/s)]).

    Returns:
        ``x`` (..., 3) [phi, theta (rad), Zc (m)] and ``x_dot`` (..., 3) (Euler-angle rates).
    """
    Tm = np.asarray(xmat, dtype=float)
    w = np.asarray(vel, dtype=float)
    terms = task_state_terms(
        Tm[..., 2],
        Tm[..., 5],
        Tm[..., 8],
        np.asarray(xpos, dtype=float)[..., 2],
        w[..., 0],
        w[..., 1],
        w[..., 2],
        w[..., 5],
    )
    x = np.empty(np.shape(terms[0]) + (3,))
    xd = np.empty_like(x)
    for k in range(3):
        x[..., k] = terms[k]
        xd[..., k] = terms[3 + k]
    return x, xd


def warning_counts(data: mujoco.MjData) -> np.ndarray:
    """Copy of MuJoCo's warning counters (see :func:`new_warnings`)."""
    return ModelIndex.warnings(data)


def new_warnings(before: np.ndarray, data: mujoco.MjData) -> list[str]:
    """Names of MuJoCo warnings raised since the counters ``before`` were taken (dm_control's
    ``check_invalid_state`` compares them after every step)."""
    return ModelIndex.new_warnings(before, data)


def platform_pose(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Platform pose and its rate from the current qpos/qvel.

    Recomputes the kinematics (``mj_kinematics``, ``mj_comPos``, ``mj_comVel``), so it is correct
    right after ``mj_step`` (whose ``xpos`` refer to the start of the step).

    Returns:
        ``q`` (6,) [Xc, Yc, Zc (m), phi, theta, psi (rad)] and ``q_dot`` (6,)
        [Xc', Yc', Zc' (m/s), phi', theta', psi' (rad/s)] (Euler-angle rates, not omega).
    """

    ix = ModelIndex.of(model)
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
    ix = ModelIndex.of(model)
    mujoco.mj_kinematics(model, data)
    return {
        "tip": data.site_xpos[ix.tip_sites].copy(),
        "ball": data.site_xpos[ix.ball_sites].copy(),
        "base": data.site_xpos[ix.base_sites].copy(),
    }


def loop_violation(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(3,) distance (m) between each leg tip and its platform ball site, from the current qpos.

    Leg 1 is joined by the ball joint (exactly 0 up to rounding); legs 2, 3 by the soft
    ``connect`` constraints.
    """
    sites = site_positions(model, data)
    return np.linalg.norm(sites["tip"] - sites["ball"], axis=1)


def apply_leg_forces(model: mujoco.MjModel, data: mujoco.MjData, F: Any) -> None:
    """Set the leg forces ``F`` (3,) (N, > 0 extends the leg) as the actuator controls."""
    ix = ModelIndex.of(model)
    data.ctrl[ix.actuators] = vector(F, 3, "F")


# ----------------------------------------------------------------------------------------------
# the reference ghost of the shipped scenes

#: Name of the mocap body of the shipped scenes (``models/scene.xml``, ``scene_massless.xml``)
#: that shows the reference pose (visual only: it does not change the dynamics).
GHOST_BODY: str = "ghost"


@dataclass(frozen=True)
class Ghost:
    """The reference ghost of a scene: where to write a reference pose so the window or frame
    shows it.

    Attributes:
        body: body id of :data:`GHOST_BODY`; mocap: its mocap index.
        base_pos: (3,) position (m) and base_R: (3, 3) orientation of the base frame in world
            coordinates (the scene may place the robot anywhere; identity without a ``base``).
    """

    body: int
    mocap: int
    base_pos: np.ndarray
    base_R: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel) -> Ghost:
        """The ghost of ``model``.

        Raises:
            ValueError: the model has no mocap body :data:`GHOST_BODY`.
        """
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, GHOST_BODY)
        if body < 0 or model.body_mocapid[body] < 0:
            raise ValueError(
                f"the scene has no mocap body {GHOST_BODY!r} (the reference ghost); "
                "use models/scene.xml or models/scene_massless.xml"
            )
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
        return cls(
            body=body,
            mocap=int(model.body_mocapid[body]),
            base_pos=data.xpos[base].copy() if base >= 0 else np.zeros(3),
            base_R=data.xmat[base].reshape(3, 3).copy() if base >= 0 else np.eye(3),
        )

    def show(self, data: mujoco.MjData, q_ref: Any) -> None:
        """Place the ghost at the pose ``q_ref`` (6,) [Xc, Yc, Zc (m), phi, theta, psi (rad)]
        of the base frame (its mocap pose; seen after the next ``mj_forward`` / viewer sync)."""
        q_ref = vector(q_ref, 6, "q_ref")
        data.mocap_pos[self.mocap] = self.base_pos + self.base_R @ q_ref[:3]
        data.mocap_quat[self.mocap] = quat_from_matrix(self.base_R @ kin.rotation(q_ref[3:6]))
