"""Effort and chattering measures against signals whose values are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rps3_mj.sim import effort

DT = 1e-3  # the paper's control period (s)


def _grid(T: float) -> np.ndarray:
    """Control instants 0, dt, ..., T (inclusive), as the plants record them."""
    return np.arange(round(T / DT) + 1) * DT


def test_total_variation_of_a_sampled_sine_is_4_amplitude_frequency() -> None:
    # A sine over whole periods, sampled at its peaks (0.25 s / 1 ms is an integer), is
    # monotone between samples, so the sampled total variation is exactly 4 A per period:
    # rate 4 A f (N/s). Legs with different amplitudes: the measure is their mean.
    t = _grid(2.0)
    A = np.array([10.0, 20.0, 30.0])
    F = A * np.sin(2 * np.pi * 1.0 * t)[:, None]
    assert effort.total_variation_rate(t, F) == pytest.approx(4 * A.mean() * 1.0, rel=1e-12)


def test_high_frequency_share_separates_two_tones() -> None:
    # Tones on exact periodogram bins (an integer number of periods in N samples, the endpoint
    # excluded): no leakage, so the power above 20 Hz is b^2 / (a^2 + b^2) to rounding.
    t = np.arange(2000) * DT
    a, b = 3.0, 1.0
    F = np.column_stack([a * np.sin(2 * np.pi * 2 * t) + b * np.sin(2 * np.pi * 100 * t)] * 3)
    assert effort.high_frequency_share(t, F) == pytest.approx(b**2 / (a**2 + b**2), rel=1e-10)
    # The cut-off is a parameter: above both tones nothing is left.
    assert effort.high_frequency_share(t, F, f_cut=200.0) == pytest.approx(0.0, abs=1e-12)


def test_high_frequency_share_of_a_constant_force_is_zero_and_short_windows_are_nan() -> None:
    t = _grid(1.0)
    assert effort.high_frequency_share(t, np.full((t.size, 3), 400.0)) == 0.0
    # 20 Hz cannot be resolved by samples 40 ms apart (Nyquist 12.5 Hz).
    coarse = np.arange(10) * 0.04
    assert math.isnan(effort.high_frequency_share(coarse, np.ones((10, 3))))


def test_force_squared_integral_and_energy_with_zero_order_hold() -> None:
    # Left Riemann sums of sin^2 over whole periods on a uniform grid equal T/2 exactly
    # (discrete orthogonality), so the zero-order-hold integral of (c sin)^2 is c^2 T / 2 per leg.
    t = _grid(2.0)
    c = np.array([1.0, 2.0, 3.0])
    F = c * np.sin(2 * np.pi * t)[:, None]
    assert effort.force_squared_integral(t, F) == pytest.approx(np.sum(c**2) * 2.0 / 2, rel=1e-12)
    # Constant force against constant rate: |F S| T per leg, whatever the signs.
    G = np.tile([100.0, -50.0, 20.0], (t.size, 1))
    S = np.tile([0.1, 0.2, -0.3], (t.size, 1))
    assert effort.actuator_energy(t, G, S) == pytest.approx((10 + 10 + 6) * 2.0, rel=1e-12)
    assert effort.rms_force(G) == pytest.approx(math.sqrt((100**2 + 50**2 + 20**2) / 3), rel=1e-14)


def test_saturation_time_counts_held_intervals_at_the_limit() -> None:
    t = _grid(1.0)
    F = np.zeros((t.size, 3))
    F[100:300, 1] = -500.0  # 200 samples of 1 ms at the limit on leg 2
    F[250:350, 0] = 500.0  # overlapping 100 samples on leg 1: union 250 samples
    assert effort.saturation_time(t, F, 500.0) == pytest.approx(0.25, rel=1e-12)
    assert effort.saturation_time(t, F, None) == 0.0


@settings(max_examples=50, deadline=None)
@given(st.floats(0.1, 1e4), st.integers(1, 8))
def test_total_variation_scales_with_amplitude_and_frequency(amp: float, f: int) -> None:
    # Property over amplitudes and whole-number frequencies: the sampled total variation never
    # exceeds the continuous 4 A f, and a sampled extremum lies within dt/2 of the true one, so
    # each is at least A cos(pi f dt): the rate is at least 4 A f cos(pi f dt).
    t = _grid(1.0)
    F = amp * np.sin(2 * np.pi * f * t)[:, None] * np.ones(3)
    rate = effort.total_variation_rate(t, F)
    assert rate <= 4 * amp * f * (1 + 1e-12)
    assert rate >= 4 * amp * f * math.cos(math.pi * f * DT) * (1 - 1e-12)


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="t must be"):
        effort.total_variation_rate(np.zeros(5), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="S must have the shape"):
        effort.actuator_energy(np.zeros(5), np.zeros((5, 3)), np.zeros((5, 2)))


def test_metrics_carry_the_effort_of_a_real_run() -> None:
    # Metrics' actuator energy takes S from second-order differences of the recorded leg
    # lengths; the exact S from the closed-form kinematics (q, q' from x, x') is the independent
    # check. Measured 3.1e-5 relative over the paper's nominal 2 s FL run (the difference sits in
    # the first steps, where the initial off-track makes l''' large); 3e-4 is 10x that, and
    # far below the differences between controllers this measure is used to rank (> 1e-2).
    from rps3_mj.model import kinematics as kin
    from rps3_mj.sim.loop import run_scenario
    from rps3_mj.sim.results import metrics
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    r = run_scenario(sc, controller="fl", plant="analytic", duration=2.0)
    m = metrics(r, [2e-3, 2e-3, 1e-3])
    q, qd = kin.full_pose_rates(r.x, r.xd, sc.plant_params)
    exact = effort.actuator_energy(r.t, r.F, kin.leg_rates(q, qd, sc.plant_params))
    assert m.actuator_energy == pytest.approx(exact, rel=3e-4)
    assert m.force_squared_integral == pytest.approx(effort.force_squared_integral(r.t, r.F))
    # The reaching phase is the run up to the slowest axis' reaching time.
    reach = r.t <= m.reach + 1e-12
    assert m.tv_reaching == pytest.approx(effort.total_variation_rate(r.t[reach], r.F[reach]))
    assert 0.0 <= m.hf_share <= 1.0
    assert m.saturation_time == 0.0  # the nominal scenario has no force limit reached
    assert {"tv_reaching", "hf_share", "actuator_energy"} <= set(m.to_dict())


def test_metrics_of_a_two_sample_result() -> None:
    """metrics() takes any result of at least 2 samples: a run of one control period (or one
    that diverged in its first) has 2; the leg rates then come from first-order differences
    (np.gradient with edge_order=2 raised ValueError here)."""
    from rps3_mj.sim.loop import run_scenario
    from rps3_mj.sim.results import metrics
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    res = run_scenario(sc, "fl", plant="analytic", duration=sc.control_dt)
    assert len(res) == 2
    m = metrics(res, (2e-3, 2e-3, 1e-3))
    assert np.isfinite(m.actuator_energy)
