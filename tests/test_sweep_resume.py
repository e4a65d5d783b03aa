"""rps3 sweep end to end: the store, resuming after SIGINT / SIGKILL (local processes and a
Dask LocalCluster), a killed worker, a changed spec, an unusable output folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rps3_mj.cli import main
from rps3_mj.files import TEMP_MARK
from rps3_mj.studies.robustness.execute import run_chunks_local, run_study
from rps3_mj.studies.robustness.runs import run_chunk
from rps3_mj.studies.robustness.spec import load_spec, parse_spec
from rps3_mj.studies.robustness.store import ChunkStore, StoreError

# 24 runs of 0.15 s in 12 chunks of ~0.2 s: long enough to interrupt midway (the signal
# follows the first chunk file within ~20 ms), short enough for CI
SPEC = """\
[study]
name = "resume"
duration = 0.15
samples = 6
seed = 3
chunk = 2

[mismatch]
R = { dist = "uniform", spread = 0.125 }
m_p = { dist = "normal", spread = 0.1 }

[noise]
pose_std = 1e-4

[grid]
"mismatch.scale" = [0.5, 2.0]
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, bytes]:
    """The uninterrupted run, in this process (workers = 1): (spec path, summary.csv)."""
    d = tmp_path_factory.mktemp("sweep")
    (d / "spec.toml").write_text(SPEC)
    _store, outcome = run_study(load_spec(d / "spec.toml"), d / "ref", workers=1)
    assert outcome.ran_runs == 24 and outcome.skipped_runs == 0
    return d / "spec.toml", (d / "ref" / "summary.csv").read_bytes()


def _finished_copy(reference, dest: Path) -> Path:
    import shutil

    shutil.copytree(reference[0].parent / "ref", dest)
    return dest


def _sweep_cmd(spec: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-c",
        "import sys; from rps3_mj.cli import main; sys.exit(main(sys.argv[1:]))",
        "sweep",
        str(spec),
        "--out",
        str(out),
        "--no-figures",
        *extra,
    ]


def _interrupt(spec: Path, out: Path, sig: int, *extra: str) -> int:
    """Start a sweep, wait for its first chunk, send ``sig`` (to the whole process group for
    SIGKILL: nothing survives), return its exit code."""
    proc = subprocess.Popen(
        _sweep_cmd(spec, out, *extra),
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    try:
        while not list((out / "chunks").glob("chunk-*.json")):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(
                    f"sweep ended or stalled before a chunk: "
                    f"{proc.communicate()[1].decode()[-2000:]}"
                )
            time.sleep(0.02)
        if sig == signal.SIGKILL:
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.send_signal(sig)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode


def _chunks(out: Path) -> int:
    return len(list((out / "chunks").glob("chunk-*.json")))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_interrupt_and_resume_local_processes(reference, tmp_path, sig):
    spec, expected = reference
    out = tmp_path / "out"
    code = _interrupt(spec, out, sig, "--workers", "2")
    assert code == (130 if sig == signal.SIGINT else -signal.SIGKILL)
    done = _chunks(out)
    assert 1 <= done < 12, "interrupted midway"
    assert not (out / "summary.csv").exists()
    res = subprocess.run(
        _sweep_cmd(spec, out, "--workers", "2"),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert f"({2 * done} already done" in res.stdout
    assert (out / "summary.csv").read_bytes() == expected


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_interrupt_and_resume_dask_local_cluster(reference, tmp_path, sig):
    pytest.importorskip("dask.distributed")
    spec, expected = reference
    out = tmp_path / "out"
    _interrupt(spec, out, sig, "--scheduler", "local", "--workers", "2")
    done = _chunks(out)
    assert 1 <= done < 12, "interrupted midway"
    res = subprocess.run(
        _sweep_cmd(spec, out, "--scheduler", "local", "--workers", "2"),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert (out / "summary.csv").read_bytes() == expected


def test_rerun_skips_everything_and_gives_the_same_table(reference, tmp_path, capsys):
    spec, expected = reference
    out = _finished_copy(reference, tmp_path / "out")
    assert main(["sweep", str(spec), "--out", str(out), "--no-figures"]) == 0
    assert "(24 already done, 0 run now" in capsys.readouterr().out
    assert (out / "summary.csv").read_bytes() == expected
    assert (out / "spec.toml").read_text() == SPEC


def _fails(*_a, **_k):
    raise AssertionError("a run started")


def test_changed_spec_is_refused_before_any_run(reference, tmp_path, capsys):
    _spec, _ = reference
    out = _finished_copy(reference, tmp_path / "out")
    changed = tmp_path / "changed.toml"
    changed.write_text(SPEC.replace("seed = 3", "seed = 4"))
    with pytest.raises(StoreError, match=r"different study \(changed: study.seed\)"):
        run_study(load_spec(changed), out, chunk_fn=_fails)
    assert main(["sweep", str(changed), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "study.seed" in err


def test_unusable_output_folder_is_one_line_before_any_run(reference, tmp_path, capsys):
    spec, _ = reference
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(StoreError, match=r"cannot be used|is a file"):
        run_study(load_spec(spec), blocker / "out", chunk_fn=_fails)
    assert main(["sweep", str(spec), "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(blocker) in err


@pytest.mark.skipif(
    hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders"
)
def test_read_only_output_folder_is_refused(reference, tmp_path):
    spec, _ = reference
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(StoreError, match="not writable"):
            run_study(load_spec(spec), ro / "out", chunk_fn=_fails)
    finally:
        ro.chmod(0o700)


def test_folder_with_foreign_files_is_refused(reference, tmp_path):
    spec, _ = reference
    (tmp_path / "summary.csv").write_text("someone else's table\n")
    with pytest.raises(StoreError, match=r"no spec\.json"):
        ChunkStore(tmp_path, load_spec(spec))
    assert (tmp_path / "summary.csv").read_text() == "someone else's table\n"


def test_a_partial_chunk_file_is_not_taken_as_done(reference, tmp_path):
    spec, expected = reference
    out = tmp_path / "out"
    s = load_spec(spec)
    store = ChunkStore(out, s)
    store.write_chunk(0, run_chunk(s, 0))
    store.chunk_path(1).write_text('{"digest": "')  # a torn write
    (out / "chunks" / ".chunk-000002.json.tmp-12345").write_text("{")  # an older version's
    (out / "chunks" / f".chunk-000003.json{TEMP_MARK}1a2b3c4d.json").write_text("{")  # today's
    assert store.done() == {0}
    run_study(s, out, workers=1)
    assert (out / "summary.csv").read_bytes() == expected
    assert not list((out / "chunks").glob(".chunk-*"))


# --------------------------------------------------------------------------------------------
# a worker killed mid-chunk loses only its chunk
# --------------------------------------------------------------------------------------------
def killing_chunk_fn(raw: dict, k: int) -> list[dict]:
    """Runs chunk k, but the first worker to get chunk 1 dies (SIGKILL) in the middle."""
    from rps3_mj.studies.robustness.execute import chunk_task

    marker = Path(os.environ["RPS3_TEST_KILL_MARKER"])
    if k == 1 and not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return chunk_task(raw, k)


@pytest.mark.slow
def test_a_killed_worker_loses_only_its_chunk(reference, tmp_path, monkeypatch):
    spec, expected = reference
    monkeypatch.setenv("RPS3_TEST_KILL_MARKER", str(tmp_path / "killed"))
    s = load_spec(spec)
    got: dict[int, list[dict]] = {}
    order: list[int] = []

    def on_chunk(k, rows):
        got[k] = rows
        order.append(k)

    restarts = run_chunks_local(
        s.raw, range(s.n_chunks), workers=2, on_chunk=on_chunk, chunk_fn=killing_chunk_fn
    )
    assert (tmp_path / "killed").exists() and restarts == 1
    assert sorted(got) == list(range(s.n_chunks)) and len(order) == s.n_chunks
    assert order.index(1) > order.index(0)  # chunk 1 was redone later
    out = tmp_path / "out"
    store = ChunkStore(out, s)
    for k, rows in got.items():
        store.write_chunk(k, rows)
    store.write_summary()
    assert (out / "summary.csv").read_bytes() == expected


def always_dies(raw: dict, k: int) -> list[dict]:
    os.kill(os.getpid(), signal.SIGKILL)
    return []


@pytest.mark.slow
def test_a_chunk_that_always_kills_its_worker_stops_the_study(reference):
    from rps3_mj.studies.robustness.execute import WorkerLost

    s = parse_spec({"study": {"samples": 1, "duration": 0.1}})
    with pytest.raises(WorkerLost, match="chunk 0 lost its worker 3 times"):
        run_chunks_local(s.raw, [0], workers=1, on_chunk=lambda k, r: None, chunk_fn=always_dies)


def test_example_runs_as_is(tmp_path, capsys):
    assert main(["sweep", "--example"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "ex.toml").write_text(text)
    s = load_spec(tmp_path / "ex.toml")
    assert s.n_runs == 16
    # run a shortened copy here (the full one is timed in validate/robustness.py --bench)
    (tmp_path / "short.toml").write_text(text.replace("duration = 1.5", "duration = 0.1"))
    assert (
        main(
            ["sweep", str(tmp_path / "short.toml"), "--out", str(tmp_path / "o"), "--workers", "1"]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "16 runs" in out
    for f in (
        "summary.csv",
        "report.md",
        "spec.toml",
        "figures/error_ecdf.png",
        "figures/success_rate.png",
        "figures/force_distribution.png",
        "figures/error_vs_parameters.png",
    ):
        assert (tmp_path / "o" / f).exists(), f


# --------------------------------------------------------------------------------------------
# validate/robustness.py stops cleanly on SIGINT and SIGTERM
# --------------------------------------------------------------------------------------------
def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_builtin_studies_script_stops_cleanly_and_resumes(tmp_path, sig):
    script = Path(__file__).resolve().parents[1] / "validate" / "robustness.py"
    out = tmp_path / "rob"
    cmd = [
        sys.executable,
        str(script),
        "--out",
        str(out),
        "--study",
        "uncertainty",
        "--draws",
        "10",
        "--duration",
        "1",
        "--workers",
        "2",
    ]  # 100 runs, 4 chunks
    proc = subprocess.Popen(
        cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    chunks = out / "uncertainty" / "chunks"
    deadline = time.monotonic() + 180
    try:
        while not list(chunks.glob("chunk-*.json")):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"ended or stalled before a chunk: {proc.communicate()}")
            time.sleep(0.02)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + sig
    last = err.strip().splitlines()[-1]
    assert f"interrupted ({signal.Signals(sig).name})" in last and "resume" in last
    assert "Traceback" not in err
    deadline = time.monotonic() + 10  # multiprocessing's resource tracker leaves once it
    while _group_alive(proc.pid):  # sees the script gone: allow it a moment
        assert time.monotonic() < deadline, "a process of the script outlived it"
        time.sleep(0.05)
    assert not list(chunks.glob(".chunk-*"))  # only whole chunks
    if sig == signal.SIGTERM:  # the same command resumes (once: slow)
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
        assert res.returncode == 0, res.stderr
        assert (out / "uncertainty" / "summary.csv").exists() and (out / "report.md").exists()
