"""``rps3 simulate``: files, table, errors, extensibility."""

from __future__ import annotations

import argparse
import io

import numpy as np
import pytest

from rps3_mj import cli
from rps3_mj.outputs.progress import ProgressBar
from rps3_mj.sim.results import Result


def test_simulate_analytic_writes_plots_data_and_table(tmp_path, capsys) -> None:
    code = cli.main(
        [
            "simulate",
            "--plant",
            "analytic",
            "--duration",
            "0.2",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "SMC (analytic)" in out and "FL (analytic)" in out and "reaching time" in out
    # a non-default duration is part of every name (two durations never share a file)
    for name in (
        "nominal_smc_analytic_200ms.npz",
        "nominal_fl_analytic_200ms.csv",
        "nominal_analytic_200ms_tracking.png",
        "nominal_analytic_200ms_error.png",
        "nominal_analytic_200ms_force.png",
        "nominal_analytic_200ms_sliding.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left
    r = Result.load(tmp_path / "nominal_smc_analytic_200ms.npz")
    assert r.metadata["scenario"] == "nominal" and r.metadata["plant"] == "analytic"
    assert len(r) == 201


def test_simulate_mujoco_default_plant(tmp_path, capsys) -> None:
    code = cli.main(
        [
            "simulate",
            "--scenario",
            "step+uncertain",
            "--controller",
            "fl",
            "--duration",
            "0.1",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert code == 0
    assert "FL (mujoco)" in capsys.readouterr().out
    r = Result.load(tmp_path / "uncertain_step_fl_mujoco_100ms")
    assert np.nanmax(r.loop_violation) < 1e-8


def test_defaults() -> None:
    args = cli.build_parser().parse_args(["simulate"])
    assert (args.scenario, args.controller, args.plant, str(args.out)) == (
        "nominal",
        ("smc", "fl"),  # --controller both
        "mujoco",
        "rps3_out",
    )


def test_unknown_scenario_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", "--scenario", "bogus"])
    assert info.value.code == 2
    assert "unknown scenario 'bogus'" in capsys.readouterr().err


def test_bad_duration_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit):
        cli.main(["simulate", "--duration", "-1"])
    assert "duration must be > 0" in capsys.readouterr().err


def test_progress_bar() -> None:
    buf = io.StringIO()
    bar = ProgressBar("smc", stream=buf)
    bar(5.0, 10.0)
    bar.close()
    assert "50%" in buf.getvalue() and "#" * 15 in buf.getvalue()


def test_subcommands_are_pluggable(capsys) -> None:
    def add_hello(sub: argparse._SubParsersAction) -> None:
        p = sub.add_parser("hello")
        p.set_defaults(func=lambda args: 7)

    cli.SUBCOMMANDS.append(add_hello)
    try:
        assert cli.main(["hello"]) == 7
    finally:
        cli.SUBCOMMANDS.remove(add_hello)
