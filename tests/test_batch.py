"""Batched closed loop: a batch gives the samples of the same runs done one by one (both
plants, with a run that diverges and one that is infeasible), per-run parameters, the MuJoCo
warning check after every step, the caller's model left alone, encoders on the analytic plant."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from rps3_mj import Params, SimulationDiverged, WorkspaceError
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.control.references import SinusoidalReference
from rps3_mj.mj import builder
from rps3_mj.sim.batch import BatchResult, simulate_batch
from rps3_mj.sim.loop import run_scenario, run_scenarios, simulate
from rps3_mj.sim.plants import MujocoPlant, PlantDiverged
from rps3_mj.sim.results import ARRAY_FIELDS, Result
from rps3_mj.sim.scenario import Disturbance
from rps3_mj.studies import scenarios

NOM = scenarios.get("nominal")
UNC = Params.paper_uncertain()
# the falling run: 5 N actuators cannot hold the 50 kg platform, the legs leave the stroke
STROKE = Params(l_min=0.40, l_max=0.70)


def _runs():
    """Four different runs: per-run controller model, gains, x0, disturbance, force limit,
    plant parameters; run 2 diverges (falls out of the stroke after ~0.1 s)."""
    g = dataclasses.replace(NOM.smc_gains, eps=(9.0, 9.0, 12.0))
    ctrls = [
        NOM.controller("smc"),
        FeedbackLinearization(UNC, NOM.fl_gains),
        NOM.controller("fl"),
        SlidingModeController(UNC, g),
    ]
    x0 = np.array([NOM.x0, NOM.x0 + [0.01, 0.0, 0.0], NOM.x0, NOM.x0 - [0.0, 0.01, 0.01]])
    dist = [
        Disturbance(),
        Disturbance("step", 100.0, 0.0, 0.05),
        Disturbance(),
        Disturbance("sine", 50.0, 2.0, 0.0),
    ]
    limits = [3000.0, None, 5.0, 3000.0]
    plants = [NOM.plant_params, NOM.plant_params, STROKE, NOM.plant_params]
    return ctrls, x0, dist, limits, plants


def _one_by_one(i: int, plant: str, duration: float) -> Result:
    ctrls, x0, dist, limits, plants = _runs()
    try:
        return simulate(
            ctrls[i],
            NOM.reference,
            x0=x0[i],
            duration=duration,
            plant_params=plants[i],
            plant=plant,
            disturbance=dist[i],
            force_limit=limits[i],
        )
    except SimulationDiverged as exc:
        return exc.result


@pytest.mark.parametrize(
    "plant, duration, threads", [("analytic", 0.25, None), ("mujoco", 0.25, 2)]
)
def test_batch_equals_runs_one_by_one(plant: str, duration: float, threads) -> None:
    ctrls, x0, dist, limits, plants = _runs()
    batch = simulate_batch(
        ctrls,
        NOM.reference,
        x0=x0,
        duration=duration,
        plant_params=plants,
        plant=plant,
        disturbance=dist,
        force_limit=limits,
        threads=threads,
    )
    assert isinstance(batch, BatchResult) and len(batch) == 4
    assert batch.status.tolist() == ["ok", "ok", "diverged", "ok"]
    assert "stroke" in batch.errors[2] or "slide range" in batch.errors[2]
    assert batch.errors[0] is None
    for i in range(4):
        single = _one_by_one(i, plant, duration)
        got = batch[i]
        assert len(got) == len(single)
        for name in ARRAY_FIELDS:
            # the same operations per run; a batched numpy call may round a last bit
            # differently from a (1, 3) one (SIMD paths), hence 1e-12 instead of equality
            np.testing.assert_allclose(
                getattr(got, name),
                getattr(single, name),
                rtol=0,
                atol=1e-12,
                err_msg=f"run {i} {name}",
            )
        for key in ("status", "samples", "saturated_samples", "controller", "sensor"):
            assert got.metadata[key] == single.metadata[key], (i, key)
    # the diverged run keeps its samples up to its divergence, the others are full length
    r2 = batch[2]
    assert 1 < len(r2) < len(batch.t)
    assert batch.divergence_time[2] == pytest.approx(r2.t[-1])
    assert np.isnan(batch.divergence_time[[0, 1, 3]]).all()
    assert np.all(np.isnan(batch.arrays["x"][2, len(r2) :]))
    assert all(len(batch[i]) == len(batch.t) for i in (0, 1, 3))


def test_batch_marks_infeasible_run_and_single_run_raises() -> None:
    bad = SinusoidalReference(mean=(0.0, 0.0, -0.1))  # below the base
    ctrl = NOM.controller("fl")
    batch = simulate_batch(
        ctrl, [NOM.reference, bad], x0=NOM.x0, duration=0.05, plant_params=NOM.plant_params
    )
    assert batch.status.tolist() == ["ok", "infeasible"]
    assert batch.samples[1] == 0 and len(batch[1]) == 0 and "infeasible" in batch.errors[1]
    np.testing.assert_array_equal(
        batch[0].x,
        simulate(ctrl, NOM.reference, x0=NOM.x0, duration=0.05, plant_params=NOM.plant_params).x,
    )
    with pytest.raises(WorkspaceError, match="infeasible"):
        simulate(ctrl, bad, x0=NOM.x0, duration=0.05, plant_params=NOM.plant_params)
    with pytest.raises(WorkspaceError, match="infeasible"):
        simulate_batch(
            ctrl,
            [NOM.reference, bad],
            x0=NOM.x0,
            duration=0.05,
            plant_params=NOM.plant_params,
            on_infeasible="raise",
        )


def test_batch_arguments_are_checked() -> None:
    ctrl = NOM.controller("smc")
    with pytest.raises(ValueError, match="disagree"):
        simulate_batch(
            ctrl,
            NOM.reference,
            x0=np.zeros((3, 3)) + NOM.x0,
            duration=0.01,
            plant_params=[NOM.plant_params] * 2,
        )
    with pytest.raises(ValueError, match="unknown record"):
        simulate_batch(
            ctrl,
            NOM.reference,
            x0=NOM.x0,
            duration=0.01,
            plant_params=NOM.plant_params,
            record=("bogus",),
        )
    b = simulate_batch(
        [ctrl],
        NOM.reference,
        x0=NOM.x0,
        duration=0.01,
        plant_params=NOM.plant_params,
        record=("e",),
    )
    assert set(b.arrays) == {"e"} and np.all(np.isnan(b[0].F)) and np.isfinite(b[0].e).all()
    with pytest.raises(IndexError):
        b[1]


def test_run_scenarios_batch_both_controllers() -> None:
    batch = run_scenarios(NOM, ["smc", "fl"], plant="analytic", duration=0.1)
    assert [r.metadata["controller"] for r in batch] == ["smc", "fl"]
    single = run_scenario(NOM, "fl", plant="analytic", duration=0.1)
    np.testing.assert_allclose(batch[1].F, single.F, rtol=0, atol=1e-12)
    assert batch[1].metadata["scenario"] == "nominal"
    # one scenario and one name are a batch of one: the type never depends on the arguments
    one = run_scenarios(NOM, "fl", plant="analytic", duration=0.1)
    assert isinstance(one, BatchResult) and len(one) == 1
    np.testing.assert_array_equal(one[0].F, single.F)
    with pytest.raises(ValueError, match="2 scenarios for 3 controllers"):
        run_scenarios([NOM, NOM], ["smc", "fl", "smc"], plant="analytic", duration=0.1)


ONE_RUN = dict(
    controller=NOM.controller("fl"), x0=NOM.x0, duration=0.01, plant_params=NOM.plant_params
)


@pytest.mark.parametrize(
    ("argument", "batch"),
    [
        ("controller", [NOM.controller("fl")] * 2),
        ("x0", [list(NOM.x0)] * 2),  # a (2, 3) list; a (3,) list is one state
        ("plant_params", (NOM.plant_params,)),
    ],
)
def test_simulate_refuses_a_batch(argument: str, batch) -> None:
    """simulate always returns one Result: a batched argument is a one-line TypeError naming
    the argument and simulate_batch (before, a BatchResult came back)."""
    kw = dict(ONE_RUN, **{argument: batch})
    with pytest.raises(TypeError) as info:
        simulate(kw.pop("controller"), NOM.reference, **kw)
    message = str(info.value)
    assert "\n" not in message and f"but {argument} is a batch" in message
    assert "simulate_batch()" in message


@pytest.mark.parametrize(
    ("scenario", "controller", "argument"),
    [(NOM, ["smc", "fl"], "controller"), ([NOM, NOM], "fl", "scenario")],
)
def test_run_scenario_refuses_a_batch(scenario, controller, argument: str) -> None:
    """run_scenario always returns one Result; a list is a one-line TypeError naming
    run_scenarios (before, a BatchResult came back)."""
    with pytest.raises(TypeError) as info:
        run_scenario(scenario, controller, plant="analytic", duration=0.01)
    message = str(info.value)
    assert "\n" not in message and f"but {argument} is a batch" in message
    assert "run_scenarios()" in message


def test_mujoco_plant_leaves_the_callers_model_alone() -> None:
    model = builder.build(NOM.plant_params, visual=False)
    model.opt.timestep = 2e-3
    r = simulate(
        NOM.controller("smc"),
        NOM.reference,
        x0=NOM.x0,
        duration=0.02,
        plant_params=NOM.plant_params,
        plant="mujoco",
        mj_model=model,
    )
    assert model.opt.timestep == 2e-3 and len(r) == 21


def test_mujoco_warning_after_any_step_is_divergence(tmp_path, monkeypatch) -> None:
    """A bad velocity makes MuJoCo warn (and reset) inside the first of several steps: the
    counters compared after every step catch it."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends the warning to ./MUJOCO_LOG.TXT
    plant = MujocoPlant(NOM.plant_params, NOM.x0, np.zeros(3), dt=1e-3)
    plant.advance(np.full(3, 160.0), np.zeros((3, 3)))  # fine
    plant.data.qvel[0] = np.nan
    with pytest.raises(PlantDiverged, match="mjWARN_BADQVEL"):
        plant.advance(np.full(3, 160.0), np.zeros((5, 3)))
    assert plant.data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number >= 1


def test_encoders_on_the_analytic_plant() -> None:
    """Encoders + exact FK give the pose run (Newton to 1e-12 m); with the controller's
    uncertain geometry the believed state differs and so does the trajectory: the option is
    used, not ignored."""
    kw = dict(plant="analytic", duration=0.3)
    pose = run_scenario(NOM, "smc", **kw)
    enc = run_scenario(NOM, "smc", sensor="encoders", **kw)
    assert enc.metadata["sensor"] == "encoders" and pose.metadata["sensor"] == "state"
    # FK residual 1e-12 m over J_x^-1 (~1/r) and the loop's gain: 1e-9 covers it
    np.testing.assert_allclose(enc.x, pose.x, rtol=0, atol=1e-9)
    unc = scenarios.get("uncertain")
    pu = run_scenario(unc, "smc", **kw)
    eu = run_scenario(unc, "smc", sensor="encoders", **kw)
    assert np.abs(eu.x - pu.x).max() > 1e-3


def test_sensor_noise_is_what_the_controller_reads() -> None:
    """A constant 1 mm offset on the Zc reading: FL (exact model, poles at -15 1/s) drives the
    READ Zc onto the reference, so the true Zc settles 1 mm below it; zero noise changes
    nothing. Per-run noise: the second run is unaffected."""
    n = 301
    noise = np.zeros((2, n, 2, 3))
    noise[0, :, 0, 2] = 1e-3
    b = simulate_batch(
        NOM.controller("fl"),
        NOM.reference,
        x0=[NOM.x0, NOM.x0],
        duration=0.3,
        plant_params=NOM.plant_params,
        sensor_noise=noise,
    )
    clean = simulate(
        NOM.controller("fl"), NOM.reference, x0=NOM.x0, duration=0.3, plant_params=NOM.plant_params
    )
    np.testing.assert_array_equal(b[1].x, clean.x)
    # the difference of the two runs obeys d'' + 2w d' + w^2 d = -w^2 c (c = 1 mm) from rest:
    # d(t) = -c (1 - (1 + w t) e^(-w t)); the zero-order hold shifts it by at most
    # dt/2 max|jerk of d| / w^2 = dt/2 c w (as in test_simulate's FL test)
    w, t, c = 15.0, 0.3, 1e-3
    expected = -c * (1 - (1 + w * t) * np.exp(-w * t))
    got = b[0].x[-1, 2] - clean.x[-1, 2]
    assert abs(got - expected) <= 0.5 * 1e-3 * c * w, (got, expected)
    with pytest.raises(ValueError, match="sensor_noise"):
        simulate_batch(
            NOM.controller("fl"),
            NOM.reference,
            x0=NOM.x0,
            duration=0.3,
            plant_params=NOM.plant_params,
            sensor_noise=np.zeros((5, 2, 3)),
        )


def test_encoder_forward_kinematics_refuses_the_mirror_mode() -> None:
    """Newton from a guess below the base converges to the mirrored assembly (Z < 0) of the
    same leg lengths; the guard refuses it instead of handing the controller a wrong pose."""
    from rps3_mj import ForwardKinematicsError
    from rps3_mj.model import kinematics as kin
    from rps3_mj.model.task_dynamics import TaskModel

    tm = TaskModel(NOM.plant_params)
    x = np.array([0.05, -0.03, 0.5])
    l = tm.terms(x, np.zeros(3)).l
    got, _ = kin.task_from_legs(l, np.zeros(3), tm.params, x + [0.01, 0.01, 0.01])
    np.testing.assert_allclose(got, x, atol=1e-10)  # Newton to 1e-12 m over J_x
    with pytest.raises(ForwardKinematicsError, match="assembly mode"):
        kin.task_from_legs(l, np.zeros(3), tm.params, [-0.05, 0.03, -0.5])
