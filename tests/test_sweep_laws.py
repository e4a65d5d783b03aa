"""rps3 sweep specs over the controllers beyond the paper's two: names in
``study.controllers``, ``[gains.<law>]`` tables and grids over their gains."""

from __future__ import annotations

import pytest
from test_sweep_spec import spec as sweep_spec

from rps3_mj.control.integral_action import FLI_GAINS
from rps3_mj.control.super_twisting import STA_GAINS
from rps3_mj.studies.robustness.runs import run_chunk
from rps3_mj.studies.robustness.spec import SpecError


def spec(**sections):
    """A one-sample spec, four runs a chunk (test_sweep_spec's helper)."""
    study = {"samples": 1, "chunk": 4, **sections.pop("study", {})}
    return sweep_spec(study=study, **sections)


def test_law_gains_default_table_and_grid() -> None:
    s = spec(
        study={"controllers": ["fli", "sta"]},
        gains={"sta": {"k2": [80.0, 80.0, 90.0]}},
        grid={"gains.fli.ki": [0.0, 1000.0]},
    )
    assert s.controllers == ("fli", "sta")
    assert [p.law_gains["fli"].ki for p in s.points] == [(0.0,) * 3, (1000.0,) * 3]
    assert s.points[0].law_gains["fli"].kp == FLI_GAINS.kp  # the law's default elsewhere
    assert s.points[0].law_gains["sta"].k2 == (80.0, 80.0, 90.0)
    assert s.points[0].law_gains["sta"].k1 == STA_GAINS.k1
    assert spec().controllers == ("smc", "fl")  # the default stays the paper's two


@pytest.mark.parametrize(
    "sections, key",
    [
        ({"gains": {"fli": {"kq": 1.0}}}, "gains.fli.kq"),
        ({"gains": {"pid": {"kp": 0.0}}}, "gains.pid.kp"),
        ({"gains": {"fli": {"ki": 1e6}}}, "gains.fli"),  # Routh: Kd Kp > Ki
        ({"grid": {"gains.sta.k3": [1.0]}}, "grid.gains.sta.k3"),
    ],
)
def test_a_bad_law_gain_is_one_line_naming_the_key(sections, key) -> None:
    with pytest.raises(SpecError, match=key.replace(".", r"\.")) as info:
        spec(**sections)
    assert "\n" not in str(info.value)


def test_a_sweep_runs_the_named_law_with_the_grid_gains() -> None:
    """FLI with Ki = 0 is FL (same rows up to the compiled vs plain-Python evaluation); with
    the default Ki the 100 N step's Zc offset (~26 mm under FL) is removed."""
    s = spec(
        study={"scenario": "step", "controllers": ["fl", "fli"], "duration": 1.0},
        disturbance={"onset": 0.0},
        initial_offset={"phi": 0.0, "theta": 0.0, "Zc": 0.0},
        grid={
            "gains.fli.ki": [0.0, FLI_GAINS.ki[0]],
            "gains.fli.kp": [225.0, FLI_GAINS.kp[0]],
            "gains.fli.kd": [30.0, FLI_GAINS.kd[0]],
        },
    )
    rows = {(r["point"], r["controller"]): r for k in range(s.n_chunks) for r in run_chunk(s, k)}
    pts = {
        (p.law_gains["fli"].ki[0], p.law_gains["fli"].kp[0], p.law_gains["fli"].kd[0]): p.index
        for p in s.points
    }
    fl_like = pts[(0.0, 225.0, 30.0)]
    fli = pts[(FLI_GAINS.ki[0], FLI_GAINS.kp[0], FLI_GAINS.kd[0])]
    key = "rms_steady_Zc_m"
    # the same law evaluated compiled (fl) and in plain Python (fli): rounding only
    assert rows[fl_like, "fli"][key] == pytest.approx(rows[fl_like, "fl"][key], rel=1e-9)
    assert rows[fl_like, "fl"][key] > 0.02  # f_Z / Kp ~ 26 mm
    assert rows[fli, "fli"][key] < rows[fli, "fl"][key] / 20.0
