"""rps3 sweep runs noisy sensors in the batch, and chooses its chunk size: the batched noise
is the run-by-run wrapper's, and a chosen chunk size survives a resume on another worker
count."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.model import core
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.results import metrics
from rps3_mj.studies.robustness.execute import (
    CHUNKS_PER_WORKER,
    COMPILED_CHUNK,
    MAX_RUN_SAMPLES,
    MUJOCO_MAX_CHUNK,
    auto_chunk,
    chunk_task,
    run_study,
)
from rps3_mj.studies.robustness.runs import run_chunk, run_one, sensor_noise
from rps3_mj.studies.robustness.sampling import draw, noise_rng
from rps3_mj.studies.robustness.sensing import NoisySensing
from rps3_mj.studies.robustness.spec import parse_spec
from rps3_mj.studies.robustness.store import ChunkStore, StoreError

BOX = {"R": {"dist": "uniform", "spread": 0.125}, "m_p": {"dist": "uniform", "spread": 0.1}}


def _spec(study=None, **sections):
    raw = {
        "study": {"name": "b", "duration": 0.3, "samples": 3, "seed": 11, **(study or {})},
        "mismatch": BOX,
    }
    raw.update(sections)
    return parse_spec(raw)


def _wrapped_run(point, d, controller, seed):
    """The same run the old way: the controller behind :class:`NoisySensing` (noise drawn
    from the run's generator inside the wrapper), simulated alone with the true state."""
    ctrl = (
        FeedbackLinearization(d.controller_params, point.fl_gains)
        if controller == "fl"
        else SlidingModeController(d.controller_params, point.smc_gains)
    )
    sc = point.scenario
    n = point.noise
    std, rate = (
        (n["pose_std"], n["pose_rate_std"])
        if point.sensor == "pose"
        else (n["encoder_std"], n["encoder_rate_std"])
    )
    x0 = sc.reference(0.0).x + np.asarray(d.initial_offset)
    wrapped = NoisySensing(
        ctrl,
        point.sensor,
        d.plant_params,
        std=std,
        rate_std=rate,
        rng=noise_rng(seed, d.sample),
        samples=int(round(point.duration / sc.control_dt)) + 1,
        control_dt=sc.control_dt,
        x0=x0,
    )
    b = simulate_batch(
        [wrapped],
        [sc.reference],
        x0=x0[None],
        duration=point.duration,
        plant_params=[d.plant_params],
        dt=sc.dt,
        control_dt=sc.control_dt,
        disturbance=[d.disturbance],
        force_limit=[sc.force_limit],
        sensor="pose",
        record=("e", "F"),
    )
    return metrics(b[0], point.band, steady_fraction=point.steady_fraction)


@pytest.mark.parametrize(
    "sensor, noise, rel",
    [
        ("pose", {"pose_std": [2e-4, 1e-4, 3e-4], "pose_rate_std": 2e-3}, 0.0),  # same sums
        # encoders: the batched forward kinematics stops its Newton iterations at 1e-12 m on
        # its own schedule (one batched call vs one per run), ~1e-11 relative in the metrics
        ("encoders", {"encoder_std": 2e-5, "encoder_rate_std": 1e-4}, 1e-8),
    ],
)
def test_batched_noise_is_the_wrappers_noise(sensor, noise, rel):
    s = _spec({"sensor": sensor, "duration": 0.4}, noise=noise, grid={"mismatch.scale": [1.0]})
    point = s.points[0]
    for sample, controller in ((0, "smc"), (2, "fl")):
        d = draw(point, s.seed, sample)
        got = run_one(point, d, controller, seed=s.seed)
        want = _wrapped_run(point, d, controller, s.seed)
        for k, ax in enumerate(("phi", "theta", "Zc")):
            key = next(c for c in got if c.startswith(f"rms_steady_{ax}_"))
            assert got[key] == pytest.approx(want.rms_steady[k], rel=rel, abs=0.0)
        assert got["peak_force_N"] == pytest.approx(want.peak_force, rel=rel, abs=0.0)


def test_noise_changes_the_run_and_a_noise_free_run_beside_a_noisy_one_is_unchanged():
    noisy = _spec({"samples": 2}, noise={"pose_std": 1e-3}, grid={"noise.pose_std": [0.0, 1e-3]})
    clean = _spec({"samples": 2})
    rows = [r for k in range(noisy.n_chunks) for r in run_chunk(noisy, k)]
    alone = [r for k in range(clean.n_chunks) for r in run_chunk(clean, k)]
    metric = "rms_steady_Zc_m"
    # grid point 0 (std 0) ran in the same batch as point 1 (std 1e-3) with zero noise rows
    assert [r[metric] for r in rows if r["point"] == 0] == [r[metric] for r in alone]
    assert [r[metric] for r in rows if r["point"] == 1] != [r[metric] for r in alone]


def test_sensor_noise_has_the_stated_std_per_channel_and_is_white():
    s = _spec(
        {"duration": 4.0}, noise={"pose_std": [1e-3, 2e-3, 3e-3], "pose_rate_std": [0.0, 0.0, 0.1]}
    )
    z = sensor_noise(s.points[0], seed=s.seed, sample=1)
    assert z.shape == (4001, 2, 3)
    std = z.reshape(4001, 6).std(axis=0, ddof=1)
    # relative standard error of a std estimate ~ 1 / sqrt(2 n); allow 5 of them
    assert np.allclose(
        std[[0, 1, 2, 5]] / [1e-3, 2e-3, 3e-3, 0.1], 1.0, atol=5 / math.sqrt(2 * 4001)
    )
    assert np.all(std[[3, 4]] == 0.0)
    lag1 = np.corrcoef(z[:-1, 0, 0], z[1:, 0, 0])[0, 1]
    assert abs(lag1) < 5 / math.sqrt(4001)
    # a function of (seed, sample) only; samples differ
    assert np.array_equal(z, sensor_noise(s.points[0], seed=s.seed, sample=1))
    assert not np.array_equal(z, sensor_noise(s.points[0], seed=s.seed, sample=2))
    assert sensor_noise(_spec().points[0], seed=1, sample=0) is None


# --------------------------------------------------------------------------------------------
# chunk size
# --------------------------------------------------------------------------------------------
def test_auto_chunk_gives_every_worker_the_same_number_of_chunks():
    s = _spec({"samples": 500, "duration": 10.0})  # 1,000 runs of 10,001 samples
    enc = _spec({"samples": 500, "duration": 10.0, "sensor": "encoders"})
    for workers in (1, 2, 3, 8):
        for spec_ in (s, enc):
            c = auto_chunk(spec_, workers)
            n_chunks = math.ceil(spec_.n_runs / c)
            assert n_chunks >= CHUNKS_PER_WORKER * workers
            assert c * 10_001 <= MAX_RUN_SAMPLES  # memory bound
    # the general loop (encoders): few large chunks; the compiled pose loop: small ones
    assert auto_chunk(enc, 2) == 250  # 4 chunks: 2 per worker
    assert auto_chunk(s, 2) == COMPILED_CHUNK  # 40 chunks
    with core.backend("numpy"):  # no compiled loop: large chunks
        assert auto_chunk(s, 2) == 250
    assert auto_chunk(_spec({"samples": 1, "controllers": ["smc"]}), 4) == 1
    mj = _spec({"samples": 100, "plant": "mujoco", "sensor": "encoders"})
    assert auto_chunk(mj, 2) <= MUJOCO_MAX_CHUNK
    with pytest.raises(ValueError, match="workers"):
        auto_chunk(s, 0)


def test_a_spec_without_chunk_has_the_same_digest_in_any_chunking():
    s = _spec()
    assert s.chunk_auto and not _spec({"chunk": 2}).chunk_auto
    t = s.with_chunk(4)
    assert t.digest == s.digest and t.chunk == 4
    assert parse_spec(t.task_raw).chunk == 4 and t.task_raw["study"]["chunk"] == 4
    assert "chunk" not in s.raw["study"]


class _Stop(KeyboardInterrupt):
    pass


def test_a_chosen_chunk_size_is_kept_when_resuming_with_other_workers(tmp_path):
    s = _spec({"samples": 6})  # 12 runs
    ref_store, _ = run_study(s, tmp_path / "ref", workers=1)
    assert ref_store.spec.chunk == auto_chunk(s, 1) == 6
    expected = (tmp_path / "ref" / "summary.csv").read_bytes()

    calls = []

    def one_then_stop(raw, k):
        if calls:
            raise _Stop
        calls.append(k)
        return chunk_task(raw, k)

    out = tmp_path / "out"
    with pytest.raises(_Stop):
        run_study(s, out, workers=1, chunk_fn=one_then_stop)
    assert ChunkStore.stored_chunk(out, s) == 6
    store, outcome = run_study(s, out, workers=3)  # auto_chunk(s, 3) would be 2
    assert store.spec.chunk == 6 and outcome.skipped_runs == 6 and outcome.ran_runs == 6
    assert (out / "summary.csv").read_bytes() == expected
    # a folder in other chunks is not silently redone in new ones
    with pytest.raises(StoreError, match="chunks of 6 runs, not 4"):
        ChunkStore(out, s.with_chunk(4))
