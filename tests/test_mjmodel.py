"""The MJCF model: files, names, state mapping, errors (rps3_mj.mjmodel)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rps3_mj import LegParams, Params, WorkspaceError
from rps3_mj.mj import analysis, builder, loader
from rps3_mj.mj import state as mj_state
from rps3_mj.model import kinematics as kin

MODELS = loader.MODEL_DIR
# Ixx != Iyy so that errors in the (Ixx - Iyy) terms cannot hide (conventions)
ASYM = Params(Ixx=4.0, Iyy=6.0, Izz=9.0)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return builder.build(ASYM, visual=False)


def random_poses(rng: np.random.Generator, n: int, params: Params) -> np.ndarray:
    """n poses over a generous workspace: |phi|, |theta| <= 0.3 rad, Zc in [0.35, 0.7] m."""
    x = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.35, 0.7, n)]
    )
    return kin.full_pose(x, params)


@pytest.mark.parametrize("name", builder.MODEL_FILES)
def test_committed_xml_is_builder_output(name: str) -> None:
    assert (MODELS / name).read_text() == builder.model_xml(name), (
        f"models/{name} is stale: run python validate/make_models.py"
    )


def test_massless_file_is_the_paper_configuration() -> None:
    """rps3_massless.xml is the builder's serialization of Params() (the paper's model)."""
    assert builder.model_xml("rps3_massless.xml") == builder.to_xml(Params())


def test_committed_meshes_are_generated() -> None:
    for name, blob in builder.visual_meshes().items():
        assert (MODELS / "assets" / name).read_bytes() == blob, name


@pytest.mark.parametrize("file", builder.MODEL_FILES)
def test_names_exist(file: str) -> None:
    m = mujoco.MjModel.from_xml_path(str(MODELS / file))
    massless = "massless" in file
    for name in builder.JOINT_NAMES:
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0, name
    for name in builder.ACTUATOR_NAMES:
        aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        assert aid >= 0, name
        assert m.actuator_gear[aid, 0] == 1.0
        if massless:
            assert m.actuator_ctrllimited[aid] == 0
        else:  # the physical file's viewer sliders
            assert m.actuator_ctrllimited[aid] == 1
            np.testing.assert_array_equal(m.actuator_ctrlrange[aid], builder.PHYSICAL_CTRLRANGE)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform") >= 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0
    assert m.neq == 2 and all(m.eq_type == mujoco.mjtEq.mjEQ_CONNECT)
    assert m.nq == 10 and m.nv == 9 and m.nu == 3
    assert massless == (loader.params_from_model(m).legs is None)


@pytest.mark.parametrize("name", ["scene.xml", "scene_massless.xml"])
def test_scene_compiles_with_cameras_and_ghost(name: str) -> None:
    m = mujoco.MjModel.from_xml_path(str(MODELS / name))
    for cam in ("iso", "side", "track"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam) >= 0, cam
    ghost = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ghost")
    assert m.body_mocapid[ghost] >= 0
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ghost_plate")
    assert m.geom_contype[gid] == 0 and m.geom_conaffinity[gid] == 0
    assert m.vis.global_.offwidth >= 1920 and m.vis.global_.offheight >= 1080


@pytest.mark.parametrize("name", builder.MODEL_FILES)
def test_load_equals_build(name: str) -> None:
    """load() restores what MJCF's 6 digits lose (geometry, leg mass properties, hold forces):
    identical to the builder's model, and params_from_model gives the matching Params."""
    loaded = loader.load(MODELS / name)
    if "massless" in name:
        params, kwargs = Params(), {}
    else:
        params, kwargs = builder.physical_params(), {"ctrlrange": builder.PHYSICAL_CTRLRANGE}
    assert loader.params_from_model(loaded) == params
    built = builder.build(params, visual=False, **kwargs)
    for field in (
        "body_pos",
        "body_quat",
        "body_ipos",
        "body_mass",
        "body_inertia",
        "body_invweight0",
        "site_pos",
        "jnt_pos",
        "jnt_axis",
        "qpos0",
        "body_gravcomp",
        "jnt_range",
        "jnt_limited",
        "key_qpos",
        "key_ctrl",
        "actuator_ctrlrange",
    ):
        np.testing.assert_array_equal(getattr(loaded, field), getattr(built, field), field)
    np.testing.assert_array_equal(loaded.opt.timestep, built.opt.timestep)
    np.testing.assert_array_equal(loaded.eq_solref, built.eq_solref)
    np.testing.assert_array_equal(loaded.eq_solimp, built.eq_solimp)


def test_bare_load_is_soft_and_rounded() -> None:
    """What the README says a bare XML load gives: 6-digit geometry, default (soft) weighting."""
    bare = mujoco.MjModel.from_xml_path(str(MODELS / "rps3_massless.xml"))
    built = builder.build(Params(), visual=False)
    gap = np.abs(bare.site_pos - built.site_pos).max()
    assert 0.0 < gap < 1e-6  # 6 significant digits of 0.3 m numbers: < 5e-7 m
    platform = mujoco.mj_name2id(bare, mujoco.mjtObj.mjOBJ_BODY, "platform")
    assert bare.body_invweight0[1:, 0].max() > 1e6 * bare.body_invweight0[platform, 0]


def test_set_state_round_trip(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(1)
    data = mujoco.MjData(model)
    for q in random_poses(rng, 20, ASYM):
        S = rng.uniform(-1.0, 1.0, 3)
        mj_state.set_state(model, data, q, S)
        l, S_out = mj_state.leg_state(model, data)
        q_out, qd_out = mj_state.platform_pose(model, data)
        # 1e-12: pure rounding of a few trigonometric compositions (measured ~1e-15)
        np.testing.assert_allclose(l, kin.leg_lengths(q, ASYM), rtol=0, atol=1e-12)
        np.testing.assert_allclose(S_out, S, rtol=0, atol=1e-12)
        np.testing.assert_allclose(q_out, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qd_out, kin.natural_complement(q, ASYM) @ S, rtol=0, atol=1e-11)
        assert mj_state.loop_violation(model, data).max() < 1e-12
        quat = data.qpos[model.jnt_qposadr[model.joint("platform_ball").id] :][:4]
        assert abs(np.linalg.norm(quat) - 1.0) < 1e-14


def test_sites_match_analytic_points(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(2)
    data = mujoco.MjData(model)
    for q in random_poses(rng, 20, ASYM):
        mj_state.set_state(model, data, q, np.zeros(3))
        sites = mj_state.site_positions(model, data)
        B = kin.ball_positions(q, ASYM)
        # 1e-12 m: rounding only; both sides carry B_i exactly by construction
        np.testing.assert_allclose(sites["tip"], B, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sites["ball"], B, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sites["base"], kin.base_points(ASYM), rtol=0, atol=1e-15)


def test_natural_complement_matches_mujoco(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(3)
    data = mujoco.MjData(model)
    for q in random_poses(rng, 20, ASYM):
        mj_state.set_state(model, data, q, np.zeros(3))
        N_mj = analysis.natural_complement(model, data)
        # 1e-10: two linear solves of condition < 1e3 on O(1) entries (measured ~1e-14)
        np.testing.assert_allclose(N_mj, kin.natural_complement(q, ASYM), rtol=0, atol=1e-10)
        np.testing.assert_allclose(kin.leg_jacobian(q, ASYM) @ N_mj, np.eye(3), atol=1e-10)


def test_inverse_leg_forces_leaves_the_callers_model_alone(
    model: mujoco.MjModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """While mj_inverse runs (constraints disabled), the caller's model keeps its flags: a
    thread stepping the same model meanwhile sees the model unchanged. The spy records what
    the caller's model looks like during the call (the old code flipped its
    mjDSBL_CONSTRAINT bit there and restored it afterwards)."""
    seen = []
    real = mujoco.mj_inverse

    def spy(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        seen.append(
            (
                m is model,
                int(model.opt.disableflags),
                bool(m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT),
            )
        )
        real(m, d)

    flags = int(model.opt.disableflags)
    monkeypatch.setattr(mujoco, "mj_inverse", spy)
    data = mujoco.MjData(model)
    q = kin.full_pose([0.1, -0.05, 0.5], ASYM)
    F, residual = analysis.inverse_leg_forces(
        model, data, q, np.array([0.1, 0.0, -0.1]), np.zeros(3)
    )
    assert seen == [(False, flags, True)]
    assert int(model.opt.disableflags) == flags
    # the forces are MuJoCo's unconstrained inverse: loads along the legs only (residual ~0,
    # measured 1e-13 N m: rounding of the least-squares solve)
    assert residual < 1e-8 and np.all(np.isfinite(F))


def test_home_keyframe_holds(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    q, _ = mj_state.platform_pose(model, data)
    np.testing.assert_allclose(q, kin.home_pose(ASYM), atol=1e-14)
    # the key's ctrl is the static leg force m_p g l / (3 Zc): accelerations vanish to solver
    # accuracy (measured ~1e-9 m/s^2)
    assert np.abs(data.qacc).max() < 1e-7


def test_bad_inputs(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    q = kin.full_pose([0.1, 0.05, 0.5], ASYM)
    off = q.copy()
    off[1] += 1e-3  # Yc off eq. (9): B1 leaves the plane Y = 0
    with pytest.raises(WorkspaceError, match="off the constraint manifold"):
        mj_state.set_state(model, data, off, np.zeros(3))
    with pytest.raises(ValueError, match=r"q must have shape \(6,\)"):
        mj_state.set_state(model, data, q[:5], np.zeros(3))
    with pytest.raises(ValueError, match="S must be finite"):
        mj_state.set_state(model, data, q, [0.0, np.nan, 0.0])
    with pytest.raises(WorkspaceError, match="cannot assemble"):
        mj_state.set_state(
            model, data, q, np.zeros(3), params=ASYM.replace(r=0.31), manifold_tol=1e-3
        )
    with pytest.raises(ValueError, match="leg_mass must be positive"):
        builder.build_spec(leg_mass=0.0)
    with pytest.raises(ValueError, match="integrator must be one of"):
        builder.build_spec(integrator="leapfrog")
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    with pytest.raises(ValueError, match="no joint named 'leg1_hinge'"):
        mj_state.leg_state(other, mujoco.MjData(other))
    with pytest.raises(ValueError, match="platform"):
        builder.stiffen_loops(other)


def test_missing_model_file_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="RPS3_MODELS"):
        loader.load(tmp_path / "nope.xml")


def test_scenes_differ_only_in_the_mechanism() -> None:
    """scene_massless.xml is scene.xml with the massless mechanism: same floor, cameras, ghost."""

    def body(name: str) -> str:
        text = (MODELS / name).read_text()
        return text[text.index("-->") + 3 :]  # after the header comment

    assert body("scene_massless.xml") == body("scene.xml").replace(
        '<include file="rps3.xml"/>', '<include file="rps3_massless.xml"/>'
    )


def test_load_default_is_the_massless_model() -> None:
    """load() keeps returning the paper's model (the renderer and validation rely on it)."""
    m = loader.load()
    cyl = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "leg1_cylinder")
    assert 2.0 * m.body_mass[cyl] == builder.LEG_MASS and m.body_gravcomp[cyl] == 1.0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ghost") >= 0


def test_stroke_limits_become_slide_ranges() -> None:
    p = Params(l_min=0.31, l_max=0.61)
    m = builder.build(p, visual=False)
    for k in (1, 2, 3):
        j = m.joint(f"leg{k}_slide").id
        assert m.jnt_limited[j] == 1
        np.testing.assert_array_equal(m.jnt_range[j], [0.31, 0.61])
    assert builder.stroke_range(Params()) is None
    assert builder.build(Params(), visual=False).jnt_limited.sum() == 0


# ----------------------------------------------------------------------------------------------
# physical legs

#: non-default legs with distinct values everywhere, so a swapped field or sign cannot hide
ODD_LEGS = LegParams(
    cylinder_mass=1.3,
    cylinder_com=0.11,
    cylinder_inertia_transverse=0.021,
    cylinder_inertia_axial=0.0031,
    rod_mass=0.7,
    rod_com=0.17,
    rod_inertia_transverse=0.0052,
    rod_inertia_axial=0.0007,
)


def test_physical_leg_bodies_are_legparams_exactly() -> None:
    """Body mass, centre of mass and inertia are LegParams' definitions, checked in the world
    frame at random poses: cylinder COM at P_i + d_c n_i, rod COM at B_i - d_r n_i, principal
    axis 3 along n_i with the axial inertia; no gravity compensation."""
    p = ASYM.replace(legs=ODD_LEGS)
    m = builder.build(p, visual=False)
    d = mujoco.MjData(m)
    cyl = [m.body(f"leg{k}_cylinder").id for k in (1, 2, 3)]
    rod = [m.body(f"leg{k}_rod").id for k in (1, 2, 3)]
    L = ODD_LEGS
    np.testing.assert_array_equal(m.body_mass[cyl], L.cylinder_mass)
    np.testing.assert_array_equal(m.body_mass[rod], L.rod_mass)
    np.testing.assert_array_equal(
        m.body_inertia[cyl], [[L.cylinder_inertia_transverse] * 2 + [L.cylinder_inertia_axial]] * 3
    )
    np.testing.assert_array_equal(
        m.body_inertia[rod], [[L.rod_inertia_transverse] * 2 + [L.rod_inertia_axial]] * 3
    )
    assert np.all(m.body_gravcomp == 0.0)
    for q in random_poses(np.random.default_rng(4), 10, p):
        mj_state.set_state(m, d, q, np.zeros(3))
        B, P = kin.ball_positions(q, p), kin.base_points(p)
        n = (B - P) / np.linalg.norm(B - P, axis=1)[:, None]
        # 1e-12 m: rounding of a few rotations (measured ~1e-16)
        np.testing.assert_allclose(d.xipos[cyl], P + L.cylinder_com * n, atol=1e-12)
        np.testing.assert_allclose(d.xipos[rod], B - L.rod_com * n, atol=1e-12)
        for i in range(3):
            for body in (cyl[i], rod[i]):  # principal axis 3 (the axial inertia) along n_i
                assert abs(d.ximat[body].reshape(3, 3)[:, 2] @ n[i] - 1.0) < 1e-12


def test_physical_home_key_holds() -> None:
    """ctrl of the home key = hold forces of the physical model: accelerations vanish."""
    m = builder.build(builder.physical_params(), visual=False)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    assert np.abs(d.qacc).max() < 1e-7  # measured 5e-10 (solver accuracy)
    F = builder.hold_forces(builder.physical_params())
    # legs carry weight: more force than the massless m_p g l / (3 Zc) = 166.7 N
    assert np.all(builder.hold_forces(Params()) + 1.0 < F)
    np.testing.assert_array_equal(m.key_ctrl[0], F)
    # second algorithm: MuJoCo's own rigid inverse dynamics (mj_inverse + loop multipliers);
    # 1e-9 relative: two solves of a well-conditioned 9x9 system (measured 1e-15)
    F_mj, residual = analysis.inverse_leg_forces(
        m, d, kin.home_pose(Params(), builder.HOME_HEIGHT), np.zeros(3), np.zeros(3)
    )
    np.testing.assert_allclose(F, F_mj, rtol=1e-9)
    assert residual < 1e-9


def test_physical_legs_do_not_change_the_massless_model() -> None:
    """legs=None keeps the paper's near-massless, gravity-compensated legs."""
    a = builder.build(ASYM, visual=False)
    legs = [a.body(f"leg{k}_{part}").id for k in (1, 2, 3) for part in ("cylinder", "rod")]
    np.testing.assert_array_equal(a.body_mass[legs], builder.LEG_MASS / 2)
    np.testing.assert_array_equal(a.body_gravcomp[legs], 1.0)
    assert a.jnt_limited.sum() == 0


def test_massless_leg_bodies_cannot_be_physical() -> None:
    with pytest.raises(ValueError, match="rod_mass must be > 0"):
        builder.build_spec(Params(legs=ODD_LEGS.replace(rod_mass=0.0)), visual=False)
