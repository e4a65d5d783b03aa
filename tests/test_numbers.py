"""Honest numbers: the summary table and the video overlay print 3 significant figures in the
units their headers name, so a 2.3e-4 mrad error never reads 0.00."""

from __future__ import annotations

import re

import numpy as np
import pytest

from rps3_mj.cli.simulate import format_table
from rps3_mj.outputs import video
from rps3_mj.sim.results import ARRAY_FIELDS, Result, metrics

NUMBER = re.compile(r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?")


def _result(e_scale: np.ndarray, n: int = 1001) -> Result:
    t = np.linspace(0.0, 1.0, n)
    arrays = {k: np.zeros((n,) if w == 1 else (n, w)) for k, w in ARRAY_FIELDS.items()}
    arrays["t"] = t
    arrays["e"] = np.sin(40 * t)[:, None] * e_scale  # RMS e_scale / sqrt(2), peak ~e_scale
    arrays["F"] = np.full((n, 3), 536.8)
    return Result(metadata={}, **arrays)


@pytest.mark.parametrize(
    "scale",
    [
        np.array([3.2e-7, 3.3e-7, 1.0e-7]),  # SMC nominal: 1e-4 mrad
        np.array([9.3e-6, 9.4e-6, 3.6e-6]),  # FL nominal
        np.array([0.05, 0.02, 0.026]),
    ],
)  # a 26 mm step offset
def test_table_shows_three_significant_figures_in_its_units(scale) -> None:
    r = _result(scale)
    m = metrics(r, [2e-3, 2e-3, 1e-3])
    table = format_table([("SMC (test)", m)])
    header, row = table.splitlines()[2], table.splitlines()[-1]
    assert "(mrad, mrad, mm)" in header and "(N)" in header and "(s, s, s)" in header
    cells = [c.strip() for c in row.split("|")[1:]]
    rms, peak = (np.array([float(v) for v in NUMBER.findall(c)]) for c in cells[:2])
    # every printed value equals the metric (mrad, mrad, mm) to 3 significant figures
    np.testing.assert_allclose(rms, 1e3 * m.rms_steady, rtol=5e-3)
    np.testing.assert_allclose(peak, 1e3 * m.peak_steady, rtol=5e-3)
    assert float(cells[3]) == pytest.approx(536.8, rel=5e-3)
    assert "0.00 " not in row


def test_table_detects_fixed_decimals() -> None:
    """The check above fails on the old fixed-decimal cell format ("{:7.2f}")."""
    value = 1e3 * 2.3e-7
    printed = float(NUMBER.findall(f"{value:7.2f}")[0])
    assert printed != pytest.approx(value, rel=5e-3)


def test_overlay_errors_have_three_significant_figures() -> None:
    ep = video.Episode(
        t=[0.0],
        q=np.zeros((1, 6)) + [0, 0, 0.5, 0, 0, 0],
        q_ref=np.zeros((1, 6)) + [0, 0, 0.5, 0, 0, 0],
        F=np.zeros((1, 3)),
    )
    e = np.array([2.3e-7, -6.4e-6, 4.2e-2])
    _, _, labels, values = video.overlay_texts(ep, 1.0, [166.7, 150.0, -20.0], e)
    lines = values.splitlines()
    assert [ln.split()[-1] for ln in lines[:3]] == ["mrad", "mrad", "mm"]
    shown = np.array([float(NUMBER.findall(ln)[0]) for ln in lines[:3]])
    np.testing.assert_allclose(shown, 1e3 * e, rtol=5e-3)
    assert lines[3].endswith(" N") and labels.splitlines()[:3] == ["e phi", "e theta", "e Zc"]


def test_effort_table_shows_each_metric_to_three_significant_figures() -> None:
    from rps3_mj.cli.simulate import format_effort_table

    r = _result(np.array([1e-3, 1e-3, 1e-3]))
    F = 536.8 + 12.3 * np.sin(2 * np.pi * 50 * r.t)[:, None] * np.ones(3)  # 50 Hz chatter
    arrays = {k: getattr(r, k) for k in ARRAY_FIELDS}
    arrays["F"] = F
    m = metrics(Result(metadata={}, **arrays), [2e-3, 2e-3, 1e-3])
    table = format_effort_table([("SMC (test)", m)])
    assert "(N/s)" in table.splitlines()[1] and "(N^2 s)" in table.splitlines()[1]
    cells = [float(v) for v in NUMBER.findall(table.splitlines()[-1].split("|")[1])]
    expected = [
        m.tv_reaching,
        m.chattering,
        m.hf_share,
        m.rms_force,
        m.force_squared_integral,
        m.actuator_energy,
        m.saturation_time,
    ]
    # 'never' / 'n/a' cells (a NaN TV over a never-reached band) are not numbers
    finite = [v for v in expected if np.isfinite(v)]
    np.testing.assert_allclose(cells, finite, rtol=5e-3)
    assert m.hf_share > 0.5  # the 50 Hz part dominates the mean-removed power
