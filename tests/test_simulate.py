"""Closed loop on both plants: convergence, reaching, disturbance rejection, plant agreement,
divergence and bad input. Gains and scenario values come from rps3_mj.scenarios."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rps3_mj import Params, SimulationDiverged, WorkspaceError
from rps3_mj.control.references import SinusoidalReference
from rps3_mj.files import json_ready
from rps3_mj.model import kinematics as kin
from rps3_mj.model.task_dynamics import TaskModel
from rps3_mj.sim.loop import run_scenario, simulate
from rps3_mj.sim.results import Result, metrics
from rps3_mj.sim.scenario import Disturbance
from rps3_mj.studies import scenarios

NOMINAL = scenarios.get("nominal")


def _run(kind: str, duration: float, *, sc=NOMINAL, **kw) -> Result:
    return simulate(
        sc.controller(kind),
        sc.reference,
        x0=sc.x0,
        duration=duration,
        plant_params=sc.plant_params,
        **kw,
    )


def _fl_closed_form(r: Result, omega: float):
    """e(t) = (e0 + (e0' + w e0) t) exp(-w t): the double pole at -w of e'' + 2w e' + w^2 e."""
    t = r.t[:, None]
    A, B = r.e[0], r.e_dot[0] + omega * r.e[0]
    ex = np.exp(-omega * t)
    e = (A + B * t) * ex
    ed = (B - omega * (A + B * t)) * ex
    edd = (-2 * omega * B + omega**2 * (A + B * t)) * ex
    return e, ed, edd


def test_fl_exact_model_gives_linear_error_dynamics() -> None:
    omega = 15.0
    assert NOMINAL.fl_gains.kp == (omega**2,) * 3 and NOMINAL.fl_gains.kd == (2 * omega,) * 3
    runs = {dt: _run("fl", 0.6, dt=dt, control_dt=dt) for dt in (5e-4, 2.5e-4)}
    errs = {}
    for dt, r in runs.items():
        e, ed, edd = _fl_closed_form(r, omega)
        errs[dt] = np.abs(r.e - e).max(axis=0)
        # ZOH bound: holding e''* over a period shifts the applied acceleration by at most
        # dt/2 * max|jerk*| (jerk* = d/dt e''* = -Kd e'' - Kp e'), and the error filter
        # 1/(s + w)^2 has L1 gain 1/w^2; RK4 error is far below that.
        jerk = -2 * omega * edd - omega**2 * ed
        bound = 0.5 * dt * np.abs(jerk).max(axis=0) / omega**2
        assert np.all(errs[dt] <= bound), (dt, errs[dt], bound)
    # and the residual is the first-order sampling effect: halving dt halves it (+-10%)
    ratio = errs[5e-4] / errs[2.5e-4]
    assert np.all((ratio > 1.8) & (ratio < 2.2)), ratio
    # convergence: at t = 0.6 s (9 time constants) the error is below 1e-3 of the initial
    # off-track (closed form: 6e-4 of it), to within the bound above
    r = runs[2.5e-4]
    assert np.all(np.abs(r.e[-1]) < 1e-3 * np.abs(r.e[0]) + errs[2.5e-4])


def test_smc_reaches_boundary_layer_in_predicted_time_and_converges() -> None:
    ctrl = NOMINAL.controller("smc")
    r = simulate(
        ctrl, NOMINAL.reference, x0=NOMINAL.x0, duration=1.0, plant_params=NOMINAL.plant_params
    )
    phi = np.array(ctrl.gains.boundary)
    gamma = np.array(ctrl.gains.gamma)
    t_bound = ctrl.reaching_time_bound(r.s[0], f_m=np.zeros(3))
    inside = np.abs(r.s) <= phi
    for k in range(3):
        i = int(np.argmax(inside[:, k]))
        assert inside[i, k]
        # the controller samples every control_dt: the switching lags by up to one period
        assert r.t[i] <= t_bound[k] + NOMINAL.control_dt, (k, r.t[i], t_bound[k])
        assert np.all(inside[i:, k]), "left the boundary layer"
        # inside the layer |e' + gamma e| <= Phi => |e(t)| <= |e(t_r)| e^(-gamma (t - t_r))
        # + Phi / gamma
        tt = r.t[i:] - r.t[i]
        env = np.abs(r.e[i, k]) * np.exp(-gamma[k] * tt) + phi[k] / gamma[k]
        assert np.all(np.abs(r.e[i:, k]) <= env * (1 + 1e-9))
    # without perturbation s -> 0 inside the layer: the error at 1 s is ~ 0
    assert np.all(np.abs(r.e[-1]) < [1e-5, 1e-5, 1e-5])


def test_step_disturbance_fl_keeps_z_error_smc_does_not() -> None:
    d = Disturbance("step", 100.0, 0.0, 0.5)
    tm = TaskModel(NOMINAL.plant_params)
    out = {}
    for kind in ("fl", "smc"):
        r = _run(kind, 2.5, disturbance=d)
        late = r.t >= 1.5  # > 10 time constants (1/15 s) after the onset
        f = np.array(
            [
                np.linalg.solve(m.Mx, m.J.T @ d.peak)
                for m in (tm.terms(x, xd) for x, xd in zip(r.x[late], r.xd[late], strict=True))
            ]
        )
        out[kind] = (r.e[late], f)
    e_fl, f = out["fl"]
    kp = NOMINAL.fl_gains.kp[2]
    # FL: e'' + Kd e' + Kp e = f(t): quasi-static error f_Z / Kp (~2.6 cm); f varies by < 1%
    # over the window, so the mean agrees to 1%
    assert np.mean(e_fl[:, 2]) == pytest.approx(np.mean(f[:, 2]) / kp, rel=0.01)
    assert np.min(e_fl[:, 2]) > 0.02
    # SMC: in the layer s = -f Phi / (beta|e| + eps) => |e| <= f_m Phi / (gamma eps) (~0.8 mm)
    e_smc, f = out["smc"]
    g = NOMINAL.smc_gains
    bound = np.abs(f).max(axis=0) * np.array(g.boundary) / (np.array(g.gamma) * np.array(g.eps))
    assert np.all(np.abs(e_smc).max(axis=0) <= bound * 1.01)
    assert np.abs(e_smc[:, 2]).max() < 0.05 * np.abs(e_fl[:, 2]).min()


@pytest.mark.parametrize("kind", ["fl", "smc"])
def test_plants_agree(kind: str) -> None:
    sc = scenarios.get("step")
    ra = run_scenario(sc, kind, plant="analytic", duration=1.0)
    rm = run_scenario(sc, kind, plant="mujoco", duration=1.0)
    np.testing.assert_array_equal(ra.t, rm.t)
    gap = np.nanmax(rm.loop_violation)
    assert np.all(np.isnan(ra.loop_violation)) and 0 < gap < 1e-8
    # MuJoCo's accelerations equal the massless-leg model to ~1e-9 relative (mjmodel,
    # validation issue); what remains is the soft loop closure: a gap g at a ball joint tilts
    # the platform by ~g / r. 20x that covers it (measured: 5e-9 rad, 2e-12 m).
    tol = 20 * gap * np.array([1 / sc.plant_params.r, 1 / sc.plant_params.r, 1.0])
    assert np.all(np.abs(ra.x - rm.x).max(axis=0) <= tol)
    np.testing.assert_allclose(ra.l, rm.l, atol=20 * gap)


def test_mujoco_encoder_sensor_and_fast_readers() -> None:
    from rps3_mj.mj import state as mj_state
    from rps3_mj.sim.plants import MujocoPlant, Sensor

    sc = NOMINAL
    x0 = sc.x0
    plant = MujocoPlant(
        sc.plant_params,
        x0,
        np.array([0.2, -0.1, 0.05]),
        dt=1e-3,
        sensor=Sensor.ENCODERS,
        estimator=sc.plant_params,
    )
    for _ in range(3):
        plant.step(np.array([170.0, 160.0, 165.0]), Disturbance(), 0.0, 5, 1e-3)
    q, qd = mj_state.platform_pose(plant.model, plant.data)
    x, xd = plant.true_state()
    np.testing.assert_allclose(x, q[[3, 4, 2]], atol=1e-14)
    np.testing.assert_allclose(xd, qd[[3, 4, 2]], atol=1e-12)
    l, S = mj_state.leg_state(plant.model, plant.data)
    np.testing.assert_array_equal(plant.legs(), l)
    assert plant.loop_violation() == pytest.approx(
        float(np.max(mj_state.loop_violation(plant.model, plant.data))), abs=1e-15
    )
    xm, xdm = plant.measure()
    # encoders + FK: exact up to the loop gap (~1e-9 m) divided by r
    np.testing.assert_allclose(xm, x, atol=1e-7)
    np.testing.assert_allclose(xdm, xd, atol=1e-6)
    # Newton of the encoder estimate (task_from_legs) == the package's forward kinematics
    qfk = kin.forward_kinematics(l, sc.plant_params, guess=q)
    xe, _ = kin.task_from_legs(l, S, sc.plant_params, x0)
    np.testing.assert_allclose(xe, qfk[[3, 4, 2]], atol=1e-11)


def test_mujoco_warning_is_divergence() -> None:
    import mujoco

    from rps3_mj.sim.plants import MujocoPlant, PlantDiverged, Sensor

    plant = MujocoPlant(
        NOMINAL.plant_params,
        NOMINAL.x0,
        np.zeros(3),
        dt=1e-3,
        sensor=Sensor.POSE,
        estimator=NOMINAL.plant_params,
    )
    plant.finish()  # no warning yet
    plant.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
    with pytest.raises(PlantDiverged, match="mjWARN_BADQACC"):
        plant.finish()


def test_encoder_run_tracks_like_pose_run() -> None:
    rp = run_scenario(NOMINAL, "smc", plant="mujoco", duration=0.3)
    re = run_scenario(NOMINAL, "smc", plant="mujoco", duration=0.3, sensor="encoders")
    # the estimate differs from the pose sensor by the loop gap / r (1e-8): same trajectory
    np.testing.assert_allclose(re.x, rp.x, atol=1e-6)
    assert re.metadata["sensor"] == "encoders"


def test_same_inputs_same_trajectory() -> None:
    a = _run("smc", 0.2)
    b = _run("smc", 0.2)
    for name in ("x", "F", "s"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert np.all(np.isfinite(a.x)) and np.all(np.isfinite(a.F))


def test_divergence_keeps_partial_result() -> None:
    # 5 N actuators cannot hold the 50 kg platform: it falls until the legs leave the stroke
    sc = NOMINAL
    plant = Params(l_min=0.40, l_max=0.70)
    with pytest.raises(SimulationDiverged, match="stroke") as info:
        simulate(
            sc.controller("fl"),
            sc.reference,
            x0=sc.x0,
            duration=2.0,
            plant_params=plant,
            force_limit=5.0,
        )
    res = info.value.result
    assert isinstance(res, Result) and 1 < len(res) < 2001
    assert res.metadata["status"] == "diverged"
    assert info.value.time == pytest.approx(res.t[-1])
    assert res.metadata["saturated_samples"] == len(res)
    assert np.all(np.abs(res.F) <= 5.0)


def test_bad_input_raises_before_running() -> None:
    sc = NOMINAL
    bad_ref = SinusoidalReference(
        mean=(0.0, 0.0, 0.3), amplitude=(0.0, 0.0, 0.4), frequency=(0.0, 0.0, 0.5)
    )
    calls = []
    with pytest.raises(WorkspaceError, match="infeasible"):
        simulate(
            sc.controller("smc"),
            bad_ref,
            x0=sc.x0,
            duration=3.0,
            plant_params=sc.plant_params,
            progress=lambda t, d: calls.append(t),
        )
    assert calls == []
    with pytest.raises(ValueError, match="multiple"):
        _run("fl", 1.0, dt=1e-3, control_dt=1.5e-3)
    with pytest.raises(ValueError, match="unknown scenario 'bogus'"):
        scenarios.get("bogus")
    with pytest.raises(ValueError, match="unknown scenario"):
        scenarios.get("step+sine")
    with pytest.raises(ValueError, match="unknown controller"):
        sc.controller("pd")
    with pytest.raises(ValueError):
        simulate(
            sc.controller("fl"),
            sc.reference,
            x0=[0.0, 0.0, 0.5],
            duration=1.0,
            plant_params=sc.plant_params,
            plant="gazebo",
        )
    with pytest.raises(WorkspaceError):  # initial state below the base
        simulate(
            sc.controller("fl"),
            sc.reference,
            x0=[0.0, 0.0, -0.1],
            duration=1.0,
            plant_params=sc.plant_params,
        )


def test_scenarios_are_defined_once() -> None:
    assert scenarios.get("step+uncertain").name == "uncertain+step"
    u = scenarios.get("uncertain")
    assert u.controller_params == Params.paper_uncertain() and u.plant_params == Params()
    s = scenarios.get("sine")
    assert s.disturbance.kind == "sine" and s.disturbance.frequency == 1.0
    assert s.disturbance(2.25) == pytest.approx(np.full(3, 100.0))
    assert np.all(s.disturbance(1.9) == 0.0)
    # SMC's eps exceeds the matched perturbation of the 100 N disturbance, with margin
    c = scenarios.get("step").controller("smc")
    assert np.all(c.margin > 1.5)


def test_result_roundtrip(tmp_path) -> None:
    r = _run("smc", 0.05, metadata={"scenario": "nominal"})
    npz, csv, side = r.save(tmp_path / "run")
    back = Result.load(npz)
    for name in ("t", "x", "F", "s", "loop_violation"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    assert back.metadata == json_ready(r.metadata)  # strict JSON: non-finite -> null/None
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("t_s,phi_rad,theta_rad,Zc_m,")  # units in the header
    assert len(lines) == 1 + len(r)
    assert json.loads(side.read_text()) == back.metadata
    m = metrics(r, NOMINAL.reach_band)
    assert m.peak_force == pytest.approx(np.abs(r.F).max())
