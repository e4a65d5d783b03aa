"""Sweep specs with implementation effects (``[implementation]`` and grids over it, refused as
``rps3 simulate`` refuses its options) and the effort columns of a study's rows (issue 20)."""

from __future__ import annotations

import math

import pytest
from test_sweep_spec import spec as sweep_spec

from rps3_mj.sim.effects import Implementation
from rps3_mj.studies.robustness.spec import SpecError


def spec(**sections):
    """A one-sample study spec (the helper of test_sweep_spec with samples = 1)."""
    return sweep_spec(**{**sections, "study": {"samples": 1, **sections.get("study", {})}})


@pytest.mark.parametrize(
    "table, match",
    [
        ({"delay": 0.0015}, r"^implementation\.delay 0\.0015 s is not a whole number of plant"),
        ({"delay": -0.001}, r"^implementation\.delay must be a number >= 0 s"),
        ({"delay": 0.2}, r"^implementation\.delay 0\.2 s is not shorter than the run"),
        ({"control_period": 0.0005}, r"^implementation\.control_period 0\.0005 s is below"),
        ({"control_period": 0.003}, r"^implementation\.control_period 0\.003 s: the run"),
        ({"actuator_bandwidth": 900}, r"^implementation\.actuator_bandwidth 900 Hz is above"),
        ({"force_rate_limit": 0}, r"^implementation\.force_rate_limit must be a number > 0"),
        ({"encoder_resolution": 1e-6}, r"^implementation\.encoder_resolution quantises the leg"),
        ({"delay": "1 ms"}, r"^implementation\.delay: expected a number, got '1 ms'"),
        ({"delay": True}, r"^implementation\.delay: expected a number"),
        ({"dleay": 0.001}, r"^implementation\.dleay: unknown key"),
        ({"pose_noise": 1e-4}, r"^implementation\.pose_noise: given by the \[noise\] section"),
        ({"seed": 3}, r"^implementation\.seed: given by study\.seed"),
    ],
)
def test_implementation_refusals_name_the_key(table: dict, match: str) -> None:
    with pytest.raises(SpecError, match=match):
        spec(implementation=table)


def test_a_grid_over_an_effect_is_checked_at_every_point() -> None:
    with pytest.raises(SpecError, match=r"implementation\.delay 0\.0025 s .* grid point"):
        spec(grid={"implementation.delay": [0.0, 0.0025]})
    with pytest.raises(SpecError, match=r"grid\.implementation\.seed: not a key that can be"):
        spec(grid={"implementation.seed": [1, 2]})


def test_ideal_values_are_the_paper_loop() -> None:
    s = spec(implementation={"delay": 0.0, "control_period": 0.001})
    assert all(p.implementation == Implementation() for p in s.points)
    assert spec().points[0].implementation.is_ideal
    s = spec(
        study={"sensor": "encoders"},
        grid={"implementation.control_period": [0.001]},
    )
    assert s.points[0].implementation.is_ideal


def test_a_grid_over_the_delay_reaches_each_point() -> None:
    s = spec(grid={"implementation.delay": [0.0, 0.002, 0.004]})
    assert [p.implementation.delay for p in s.points] == [0.0, 0.002, 0.004]


def test_rows_carry_the_effort_of_their_run() -> None:
    # one FL run of the nominal scenario, 1 s: its row's effort columns are the metrics of the
    # same run made directly (same scenario, plant, duration: no drawn quantity)
    from rps3_mj.sim.loop import run_scenario
    from rps3_mj.sim.results import metrics
    from rps3_mj.studies import scenarios
    from rps3_mj.studies.robustness.runs import EFFORT_COLUMNS, METRIC_COLUMNS, run_chunk

    s = spec(study={"duration": 1.0, "controllers": ["fl"]})
    (row,) = run_chunk(s, 0)
    assert set(EFFORT_COLUMNS) <= set(METRIC_COLUMNS) <= set(row)
    sc = scenarios.get("nominal")
    res = run_scenario(sc, "fl", plant="analytic", duration=1.0)
    m = metrics(res, sc.reach_band, steady_fraction=0.5)
    assert math.isfinite(m.tv_reaching) and m.actuator_energy > 0  # something to compare
    for col, name in EFFORT_COLUMNS.items():
        assert row[col] == pytest.approx(getattr(m, name), rel=1e-9, abs=1e-12), col


@pytest.mark.parametrize(
    "table, needle",
    [
        ("delay = 0.0015", "implementation.delay 0.0015 s is not a whole number of plant steps"),
        ("actuator_bandwidth = 800.0", "implementation.actuator_bandwidth 800 Hz is above"),
    ],
)
def test_rps3_sweep_refuses_a_bad_implementation_in_one_line(tmp_path, table, needle) -> None:
    import subprocess
    import sys

    spec_file = tmp_path / "s.toml"
    spec_file.write_text(
        f'[study]\nname = "tiny"\nduration = 0.1\nsamples = 1\n\n[implementation]\n{table}\n',
        encoding="utf-8",
    )
    res = subprocess.run(
        [sys.executable, "-c", "import sys; from rps3_mj.cli import main; sys.exit(main())",
         "sweep", str(spec_file), "--out", str(tmp_path / "o"), "--workers", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr[-2000:]
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("rps3 sweep: error:"), res.stderr
    assert needle in res.stderr, res.stderr
    assert not (tmp_path / "o").exists()  # refused before the study folder is made
