"""The plot worker (rps3 simulate's second process for its figures) writes exactly the files
that drawing in-process writes, reports each as it completes, and falls back to drawing
in-process when it cannot do the job; stopped mid-way it leaves no temporary file."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from rps3_mj.outputs import plots
from rps3_mj.outputs.plot_worker import PlotWorker
from rps3_mj.sim.loop import run_scenarios
from rps3_mj.studies import scenarios


@pytest.fixture(scope="module")
def results():
    batch = run_scenarios(scenarios.get("nominal"), ["smc", "fl"], plant="analytic", duration=0.3)
    return list(batch)


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_worker_writes_the_in_process_files(results, tmp_path):
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    expect = plots.save_figures(results, here, "run")
    reported: list[Path] = []
    with PlotWorker.start() as worker:
        paths = worker.save_figures(results, there, "run", on_done=reported.append)
        assert worker.used  # drawn by the other process, not by the fallback
    assert [p.name for p in paths] == [p.name for p in expect] == [p.name for p in reported]
    assert len(paths) == 4
    assert _files(there) == _files(here)  # byte for byte


def test_a_worker_that_cannot_start_draws_here(results, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "executable", str(tmp_path / "no-such-python"))
    worker = PlotWorker.start()
    reported: list[Path] = []
    paths = worker.save_figures(results, tmp_path, "run", on_done=reported.append)
    assert not worker.used
    assert paths == reported and all(p.is_file() for p in paths) and len(paths) == 4


def test_a_failing_worker_gives_the_genuine_error(results, tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the folder should be")
    with PlotWorker.start() as worker:
        with pytest.raises(OSError):
            worker.save_figures(results, blocker, "run")
        assert not worker.used
    assert blocker.read_text() == "a file where the folder should be"


def test_stopping_a_drawing_worker_leaves_only_reported_complete_files(results, tmp_path):
    reported: list[Path] = []
    worker = PlotWorker.start()
    worker.submit(results, tmp_path, "run", on_done=reported.append)
    worker.close()  # SIGTERM while it imports or draws
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(p.name for p in reported)  # no temporary file, nothing unreported
    for p in reported:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_error_in_on_done_while_stopping_is_not_hidden(results, tmp_path):
    """close() reports the completed figures to on_done; an exception raised there is the
    caller's bug and must reach it (it was swallowed with the end of the worker's stream)."""

    def on_done(path: Path) -> None:
        raise RuntimeError(f"on_done failed for {path.name}")

    worker = PlotWorker.start()
    worker.submit(results, tmp_path, "run", on_done=on_done)
    deadline = time.monotonic() + 240.0  # worker start + one figure on a loaded machine
    while not list(tmp_path.glob("run*.png")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob("run*.png")), "the worker completed no figure"
    with pytest.raises(RuntimeError, match=r"on_done failed for run.*\.png"):
        worker.close()


def test_an_unused_worker_quits():
    worker = PlotWorker.start()
    worker.close()  # returns (the worker read its quit request), idempotent
    worker.close()
    assert not worker.used
