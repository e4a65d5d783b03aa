"""The one progress reporter (rps3_mj.outputs.progress.ProgressBar) with the sweep's ETA: the
rate counts only work done since the first call, so a resumed sweep does not claim the chunks
an earlier run finished."""

from __future__ import annotations

import io

from rps3_mj.cli.sweep import SweepProgress
from rps3_mj.outputs import progress


def test_eta_uses_the_rate_since_the_first_call(monkeypatch) -> None:
    clock = iter([0.0, 100.0, 110.0])  # construction, first call, second call (s)
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    out = io.StringIO()
    bar = SweepProgress(out, enabled=True)
    bar(400, 1000)  # resumed: 400 runs were already on disk
    bar(500, 1000)  # 100 runs in 10 s -> 10 runs/s, 500 left -> ETA 50 s
    last = out.getvalue().split("\r")[-1]
    assert "500/1000 runs" in last
    assert "10.0 runs/s" in last
    assert "ETA     50 s" in last


def test_disabled_bar_writes_nothing() -> None:
    out = io.StringIO()
    bar = SweepProgress(out, enabled=False)
    bar(1, 2)
    bar.close()
    assert out.getvalue() == ""
