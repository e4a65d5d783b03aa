"""The implementation-effects record (rps3_mj.sim.effects): whole plant steps, every refusal
naming its option, and strict-JSON metadata."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rps3_mj.sim.effects import OPTIONS, Implementation

DT = 1e-3
DURATION = 10.0


def test_default_is_ideal_and_the_paper_loop() -> None:
    imp = Implementation()
    assert imp.is_ideal and imp.tau is None
    assert imp.steps(DT) == (1, 0)
    imp.validate(DT, DURATION, sensor="pose")
    assert Implementation(seed=3).is_ideal  # a seed alone draws nothing
    for change in (
        dict(control_period=DT),  # explicit: an effect even at the plant step
        dict(delay=DT),
        dict(actuator_bandwidth=200.0),
        dict(force_rate_limit=1e4),
        dict(encoder_resolution=1e-6),
        dict(pose_noise=1e-4),
        dict(rate_noise=1e-3),
    ):
        assert not Implementation(**change).is_ideal, change


@given(n=st.integers(1, 10_000), dt=st.sampled_from([1e-3, 5e-4, 2e-4, 1e-4, 2.5e-3]))
def test_whole_steps_of_decimal_values(n: int, dt: float) -> None:
    # n * dt as a user types it (a decimal, rounded to 12 significant digits): exactly n steps
    value = float(f"{n * dt:.12g}")
    imp = Implementation(control_period=value, delay=value)
    assert imp.steps(dt) == (n, n)


@given(n=st.integers(0, 1000), frac=st.floats(1e-6, 1 - 1e-6))
def test_values_between_steps_are_refused_with_both_neighbours(n: int, frac: float) -> None:
    value = (n + frac) * DT
    with pytest.raises(ValueError, match=r"^--delay .* not a whole number of plant steps") as e:
        Implementation(delay=value).steps(DT)
    assert f"use {n * DT:g} or {(n + 1) * DT:g}" in str(e.value)


def test_tau_is_the_first_order_time_constant_of_the_bandwidth() -> None:
    # -3 dB at f: |1 / (1 + i 2 pi f tau)| = 1 / sqrt(2), independently of the formula
    f = 37.0
    tau = Implementation(actuator_bandwidth=f).tau
    assert tau is not None
    assert abs(1.0 / (1.0 + 2j * math.pi * f * tau)) == pytest.approx(1 / math.sqrt(2), rel=1e-12)


@pytest.mark.parametrize(
    "kwargs, sensor, match",
    [
        (dict(delay=-1e-3), None, r"^--delay must be a number >= 0 s, got -0.001$"),
        (dict(delay=math.nan), None, r"^--delay must be a number >= 0 s"),
        (dict(control_period=-1e-3), None, r"^--control-period must be a number > 0 s"),
        (dict(control_period=0.0), None, r"^--control-period must be a number > 0 s"),
        (dict(control_period=5e-4), None, r"^--control-period 0.0005 s is below the plant step"),
        (dict(control_period=1.5e-3), None, r"^--control-period 0.0015 s is not a whole number"),
        (dict(control_period=20.0), None, r"^--control-period 20 s is longer than the run"),
        (dict(control_period=3e-3), None, r"^--control-period 0.003 s: the run \(10 s\) is not"),
        (dict(delay=2.5e-3), None, r"^--delay 0.0025 s is not a whole number .* 0.002 or 0.003"),
        (dict(delay=10.0), None, r"^--delay 10 s is not shorter than the run \(10 s\)"),
        (dict(delay=12.0), None, r"^--delay 12 s is not shorter than the run"),
        (dict(actuator_bandwidth=0.0), None, r"^--actuator-bandwidth must be a number > 0 Hz"),
        (dict(actuator_bandwidth=-5.0), None, r"^--actuator-bandwidth must be a number > 0 Hz"),
        (dict(actuator_bandwidth=501.0), None, r"^--actuator-bandwidth 501 Hz is above the Nyq"),
        (dict(actuator_bandwidth=math.inf), None, r"^--actuator-bandwidth must be a number > 0"),
        (dict(force_rate_limit=0.0), None, r"^--force-rate-limit must be a number > 0 N/s"),
        (dict(encoder_resolution=-1e-6), None, r"^--encoder-resolution must be a number > 0 m"),
        (dict(encoder_resolution=1e-6), "pose", r"^--encoder-resolution quantises the leg enc"),
        (dict(pose_noise=-1.0), None, r"^--pose-noise must be a number >= 0 \(rad, rad, m\)"),
        (dict(rate_noise=math.inf), None, r"^--rate-noise must be a number >= 0"),
        (dict(seed=-1), None, r"^--seed must be a whole number >= 0, got -1$"),
        (dict(seed=1.5), None, r"^--seed must be a whole number >= 0"),
        (dict(seed=True), None, r"^--seed must be a whole number >= 0"),
        (dict(delay="1ms"), None, r"^--delay must be a number >= 0 s, got '1ms'$"),
    ],
)
def test_refusals_name_the_option_and_say_why(kwargs: dict, sensor: str | None, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Implementation(**kwargs).validate(DT, DURATION, sensor=sensor)


def test_refusals_use_the_spelling_they_are_given() -> None:
    names = {k: f"implementation.{k}" for k in OPTIONS}
    with pytest.raises(ValueError, match=r"^implementation\.delay 0\.0025 s is not a whole"):
        Implementation(delay=2.5e-3).validate(DT, DURATION, names=names)


def test_admissible_edges() -> None:
    # the Nyquist rate itself, a delay one step short of the run, a period equal to the run
    Implementation(actuator_bandwidth=500.0).validate(DT, DURATION)
    Implementation(delay=DURATION - DT).validate(DT, DURATION)
    Implementation(control_period=DURATION).validate(DT, DURATION)
    Implementation(encoder_resolution=1e-6).validate(DT, DURATION, sensor="encoders")
    with pytest.raises(ValueError, match="plant step and duration must be > 0"):
        Implementation().validate(0.0, DURATION)


def test_to_dict_is_strict_json_and_round_trips() -> None:
    imp = Implementation(
        control_period=4e-3, delay=2e-3, actuator_bandwidth=50.0, pose_noise=1e-4, seed=7
    )
    d = imp.to_dict()
    text = json.dumps(d, allow_nan=False)  # strict JSON: no NaN/Infinity
    back = json.loads(text)
    assert back["force_rate_limit_N_per_s"] is None and back["encoder_resolution_m"] is None
    assert back["tau_s"] == pytest.approx(1 / (2 * math.pi * 50.0), rel=1e-15)
    assert Implementation.from_dict(back) == imp
    assert Implementation.from_dict(Implementation().to_dict()).is_ideal
    with pytest.raises(ValueError, match="unknown implementation key"):
        Implementation.from_dict({"delay": 1e-3})


def test_frozen() -> None:
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        Implementation().delay = 1.0  # type: ignore[misc]
