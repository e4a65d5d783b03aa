"""`rps3 simulate --video` and `rps3 render` end to end (short analytic runs, tiny frames)."""

from __future__ import annotations

import numpy as np
import pytest
from test_render import needs_gl

from rps3_mj.cli import main

imageio = pytest.importorskip("imageio.v3")


@needs_gl
def test_simulate_video_and_render(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "simulate",
            "--plant",
            "analytic",
            "--duration",
            "0.4",
            "--video",
            "--size",
            "160x120",
            "--fps",
            "10",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    video = out / "nominal_analytic_400ms.mp4"
    frames = imageio.imread(video)
    # real-time playback: frames at 0, 0.1, ..., 0.4 s -> 5 frames; --size is the whole frame,
    # which holds the SMC and FL panels side by side (80 px each)
    assert frames.shape == (5, 120, 160, 3)
    for panel in (frames[:, :, :80], frames[:, :, 80:]):
        assert panel.std() > 5.0  # not blank (a uniform panel has std ~0)
    assert "nominal_analytic_400ms.mp4" in capsys.readouterr().out

    single = tmp_path / "smc.mp4"
    code = main(
        [
            "render",
            str(out / "nominal_smc_analytic_400ms.npz"),
            "-o",
            str(single),
            "--size",
            "160x120",
            "--fps",
            "10",
            "--slowmo",
            "2",
            "--no-progress",
        ]
    )
    assert code == 0
    frames = imageio.imread(single)
    # slow motion x2: 0.4 s of simulation last 0.8 s -> 9 frames at 10 fps; one panel
    assert frames.shape == (9, 120, 160, 3)
    # uint8 frames are always finite: check the content instead (not a blank panel)
    assert frames.dtype == np.uint8 and frames.std() > 5.0


def test_render_missing_file_is_a_clear_error(tmp_path, capsys):
    code = main(["render", str(tmp_path / "nope.npz"), "-o", str(tmp_path / "v.mp4")])
    assert code == 2
    assert "nope.npz" in capsys.readouterr().err
