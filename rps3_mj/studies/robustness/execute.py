"""Running a study's unfinished chunks: in this process, on local worker processes, or on Dask.

* ``workers == 1`` without a scheduler: in this process.
* local processes (default for ``workers > 1``): ``workers`` long-lived ``spawn`` processes,
  each given one chunk at a time over a pipe. A worker that dies (killed, out of memory)
  loses only the chunk it was running: the others keep going, a new worker replaces it and
  its chunk is run again (up to ``retries`` times, then the study stops with an error).
* Dask (``scheduler="local"`` for a :class:`dask.distributed.LocalCluster` of ``workers``
  processes, or a scheduler address such as ``"tcp://10.0.0.5:8786"``): one task per chunk;
  Dask reruns the chunk of a lost worker on another one. The workers need ``rps3_mj``
  installed (same version); they receive the spec as a plain dict and return rows, so they
  need no shared file system: only this process writes to the store.

Whatever the executor, every finished chunk is written to the store as soon as it arrives,
and the rows do not depend on the executor (pure function of spec and chunk index).

Chunk size. A spec without ``study.chunk`` gets :func:`auto_chunk` when the study starts,
recorded in ``DIR/spec.json`` and reused by every resume (whatever ``--workers`` is then).
Why it matters (measured on this shared 2-core machine, analytic plant, 10 s runs, noisy):

* the general lockstep loop of :func:`~rps3_mj.sim.batch.simulate_batch` (the encoder
  sensor, the numpy backend) pays a fixed ~0.2-0.3 ms of Python per control step whatever
  the batch size (2-3 s per 10 s chunk) on top of ~4 us per run and step: chunks of 20 spent
  most of their time in that fixed part (1,000 runs in 50 chunks: ~100 s of it), so these
  studies get few large chunks (``CHUNKS_PER_WORKER`` per worker);
* the compiled loops (pose sensor: ``sim.analytic_rollout``, ``sim.mujoco_rollout``) have no
  such fixed part (~20 ms of CPU per analytic run in chunks of 25 or 250 alike), and there
  small chunks were faster end to end: 1,000 runs in chunks of 20-25 took 20-24 s (4 runs),
  in chunks of 250 24-49 s (5 runs), load average 4-7 from other sessions: many chunks keep
  both workers busy to the end when the load on the cores changes (on a quiet machine both
  took ~12 s). These get chunks of ``COMPILED_CHUNK`` runs.

The other per-chunk costs are small: a worker process starts once (import and numba cache
load ~1.5-2 s), the feasibility checks are batched per chunk, a chunk's rows are a few kB of
JSON.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any

from rps3_mj.studies.robustness.runs import run_chunk
from rps3_mj.studies.robustness.spec import StudySpec, parse_spec
from rps3_mj.studies.robustness.store import ChunkStore

__all__ = [
    "CHUNKS_PER_WORKER",
    "COMPILED_CHUNK",
    "GREETING_MAX_BYTES",
    "GREETING_S",
    "MAX_RUN_SAMPLES",
    "MUJOCO_MAX_CHUNK",
    "PROBE_DEADLINE_S",
    "ChunkFn",
    "ClusterInfo",
    "Outcome",
    "ProgressFn",
    "SchedulerError",
    "WorkerLost",
    "auto_chunk",
    "planned_chunk",
    "probe_scheduler",
    "require_distributed",
    "run_chunks_dask",
    "run_chunks_local",
    "run_study",
]

#: Chunks per worker a chosen chunk size aims at: few and large amortise the loop's fixed
#: cost per step (module docstring); two rather than one halve what an interrupt loses and
#: let a worker that is faster (a less loaded core) take more.
CHUNKS_PER_WORKER = 2
#: At most this many run-samples per chunk: memory, ~100 bytes per run-sample (the recorded
#: error and force, and the sensor noise when there is some), so ~0.5 GB per worker.
MAX_RUN_SAMPLES = 5_000_000
#: MuJoCo runs cost ~10-50x an analytic run per step, so the fixed part matters less and
#: smaller chunks keep resuming fine-grained: at most this many runs per chunk.
MUJOCO_MAX_CHUNK = 25
#: Runs per chunk of a study that the compiled loops run (pose sensor, numba backend).
COMPILED_CHUNK = 25

#: ``chunk_fn(spec_raw, k) -> rows``: the work of one chunk (module-level, picklable).
ChunkFn = Callable[[dict, int], list[dict]]
#: ``progress(runs_done, runs_total)``.
ProgressFn = Callable[[int, int], None]

_SPEC_CACHE: dict[str, StudySpec] = {}


def chunk_task(raw: dict, k: int) -> list[dict]:
    """The default chunk function: parse the spec (cached per process) and run chunk k."""
    from rps3_mj.studies.robustness.spec import canonical_json

    key = canonical_json(raw)
    spec = _SPEC_CACHE.get(key)
    if spec is None:
        spec = _SPEC_CACHE.setdefault(key, parse_spec(raw))
    return run_chunk(spec, k)


def auto_chunk(spec: StudySpec, workers: int) -> int:
    """The chunk size for ``spec`` on ``workers`` workers (module docstring): at least
    ``CHUNKS_PER_WORKER`` chunks per worker; chunks of at most ``COMPILED_CHUNK`` runs when
    every grid point uses the pose sensor with the numba backend (the compiled loops), of at
    most ``MUJOCO_MAX_CHUNK`` runs on MuJoCo, and of at most ``MAX_RUN_SAMPLES`` run-samples;
    rounded up to a multiple of ``workers`` chunks so that every worker gets the same
    number."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    from rps3_mj.model import core

    n = spec.n_runs
    per_run = max(int(round(p.duration / p.scenario.control_dt)) + 1 for p in spec.points)
    n_chunks = max(workers * CHUNKS_PER_WORKER, math.ceil(n * per_run / MAX_RUN_SAMPLES))
    if all(p.sensor == "pose" for p in spec.points) and core.active_backend() == "numba":
        n_chunks = max(n_chunks, math.ceil(n / COMPILED_CHUNK))
    if any(p.plant_name == "mujoco" for p in spec.points):
        n_chunks = max(n_chunks, math.ceil(n / MUJOCO_MAX_CHUNK))
    n_chunks = math.ceil(n_chunks / workers) * workers
    return max(1, math.ceil(n / n_chunks))


def planned_chunk(spec: StudySpec, out: str | os.PathLike[str], workers: int) -> int:
    """The chunk size ``spec`` runs in: its ``study.chunk``, else the one ``out`` holds it in
    (a resume), else :func:`auto_chunk` for ``workers``."""
    if not spec.chunk_auto:
        return spec.chunk
    stored = ChunkStore.stored_chunk(out, spec)
    return stored if stored is not None else auto_chunk(spec, workers)


class WorkerLost(RuntimeError):
    """A chunk killed its worker more often than allowed."""


@dataclass(frozen=True)
class Outcome:
    """What :func:`run_study` did.

    Attributes:
        total_runs: runs in the study; skipped_runs: already in the store when it started;
        ran_runs: run now; worker_restarts: workers that died and were replaced.
    """

    total_runs: int
    skipped_runs: int
    ran_runs: int
    worker_restarts: int = 0


def _worker_main(conn: Any, chunk_fn: ChunkFn, raw: dict) -> None:
    """A local worker: receive chunk indices, send back (k, rows) or (k, error text).

    It ignores SIGINT (a Ctrl-C reaches the whole process group): the parent stops it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            k = conn.recv()
        except (EOFError, OSError):
            return
        if k is None:
            return
        try:
            rows = chunk_fn(raw, k)
            msg: tuple[str, int, Any] = ("ok", k, rows)
        except Exception as exc:  # noqa: BLE001 - a bug or a bad spec: reported to the parent, not hung
            msg = ("error", k, f"{type(exc).__name__}: {exc}")
        try:
            conn.send(msg)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    """One local worker process and its pipe; ``chunk`` is what it runs (None: idle)."""

    def __init__(self, ctx: Any, chunk_fn: ChunkFn, raw: dict) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, chunk_fn, raw), daemon=True)
        self.proc.start()
        child.close()
        self.chunk: int | None = None

    def give(self, k: int | None) -> None:
        self.chunk = k
        self.conn.send(k)

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=0.5 if self.chunk is None else 0.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join()
        self.conn.close()


def run_chunks_local(
    raw: dict,
    chunks: Sequence[int],
    *,
    workers: int,
    on_chunk: Callable[[int, list[dict]], None],
    chunk_fn: ChunkFn = chunk_task,
    retries: int = 2,
) -> int:
    """Run ``chunks`` on ``workers`` local processes; ``on_chunk(k, rows)`` in this process
    as each one finishes. Returns the number of workers that died and were replaced.

    Raises:
        WorkerLost: a chunk lost its worker more than ``retries`` times.
        RuntimeError: a chunk raised (the message names the chunk).
    """
    ctx = multiprocessing.get_context("spawn")
    pending = list(chunks)[::-1]  # pop() from the end: ascending order
    failures: dict[int, int] = {}
    pool: list[_Worker] = []
    restarts = 0

    def feed(w: _Worker) -> None:
        w.give(pending.pop() if pending else None)

    try:
        for _ in range(min(workers, len(pending))):
            w = _Worker(ctx, chunk_fn, raw)
            pool.append(w)
            feed(w)
        while True:
            busy = [w for w in pool if w.chunk is not None]
            if not busy:
                break
            ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy]))
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                k = w.chunk
                assert k is not None  # busy: it holds a chunk
                msg = None
                try:
                    if w.conn.poll():
                        msg = w.conn.recv()
                except (EOFError, OSError):
                    msg = None
                if msg is None:  # the worker died while running chunk k
                    w.proc.join()
                    failures[k] = failures.get(k, 0) + 1
                    if failures[k] > retries:
                        raise WorkerLost(
                            f"chunk {k} lost its worker {failures[k]} times "
                            f"(last exit code {w.proc.exitcode}); giving up"
                        )
                    w.chunk = None
                    w.stop()
                    pool.remove(w)
                    pending.append(k)
                    restarts += 1
                    nw = _Worker(ctx, chunk_fn, raw)
                    pool.append(nw)
                    feed(nw)
                    continue
                status, k_msg, payload = msg
                if status == "error":
                    raise RuntimeError(f"chunk {k_msg} failed: {payload}")
                on_chunk(k_msg, payload)
                feed(w)
    finally:
        for w in pool:
            w.stop()
    return restarts


#: Seconds :func:`probe_scheduler`'s subprocess may take to start, ``import distributed``,
#: connect and ask for the workers (measured 8 s at load average 2, over 20 s at load 17 on
#: 2 cores). A server that is not a Dask scheduler is found sooner, by its greeting.
PROBE_DEADLINE_S = 60.0
#: Largest first message (bytes) a scheduler's greeting may announce: its handshake is a small
#: dict (~100 B); an HTTP reply or noise read as a length is astronomically larger.
GREETING_MAX_BYTES = 1 << 20

# Run by probe_scheduler in a fresh interpreter: connect, ask the scheduler for its workers,
# print them as one JSON line. Whatever goes wrong (a server that is not a Dask scheduler can
# make the handshake wait forever or read a reply as a frame length of exabytes), the parent
# kills it at its deadline or reads its exit status: this process never hangs on it.
_PROBE_CODE = """
import json, sys
from dask.distributed import Client
with Client(sys.argv[1], timeout=sys.argv[2]) as c:
    ws = c.scheduler_info(n_workers=-1).get("workers", {})
    print(json.dumps({"workers": len(ws),
                      "threads": sum(int(w.get("nthreads", 0)) for w in ws.values()),
                      "memory_limits": [float(w.get("memory_limit") or 0) for w in ws.values()]}))
"""


_NEEDS_DASK = (
    "--scheduler needs dask.distributed: pip install 'rps3_mj[dask]' "
    "(or pip install 'dask[distributed]')"
)


def require_distributed() -> None:
    """Raise a one-line ``RuntimeError`` with the install hint when dask.distributed is not
    installed (checked without importing it: ~2 s)."""
    import importlib.util

    if importlib.util.find_spec("distributed") is None:
        raise RuntimeError(_NEEDS_DASK)


class SchedulerError(RuntimeError):
    """The ``--scheduler`` address does not answer as a Dask scheduler (one line)."""


@dataclass(frozen=True)
class ClusterInfo:
    """What a Dask scheduler reported (:func:`probe_scheduler`).

    Attributes:
        workers: connected workers; threads: their threads in total; memory_limits: each
            worker's memory limit (bytes, 0 when it has none).
    """

    workers: int
    threads: int
    memory_limits: tuple[float, ...]


def probe_scheduler(address: str, *, deadline_s: float = PROBE_DEADLINE_S) -> ClusterInfo:
    """Ask the Dask scheduler at ``address`` for its workers. First, on ``tcp://``, one
    connection must be greeted within :data:`GREETING_S` as Dask does (a scheduler speaks
    first, a size-prefixed frame): an HTTP server (the dashboard), a silent or a garbling one
    fails here; then a Dask client in a subprocess, killed after ``deadline_s`` seconds,
    asks for the workers. Either way a :class:`SchedulerError` comes in bounded time.

    Raises:
        SchedulerError: no answer within the deadline, refused, or not a Dask scheduler.
        RuntimeError: dask.distributed is not installed.
    """
    require_distributed()
    _check_greets(address, timeout_s=min(5.0, deadline_s))
    connect_s = max(1.0, deadline_s - 6.0)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_CODE, address, f"{connect_s:g}s"],
            check=False,
            capture_output=True,
            text=True,
            timeout=deadline_s,
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        raise SchedulerError(
            f"--scheduler {address}: it greets as a Dask scheduler, but a Dask client got "
            f"no answer from it within {deadline_s:g} s"
        ) from None
    last = (proc.stdout.strip().splitlines() or [""])[-1]
    if proc.returncode != 0 or not last.startswith("{"):
        lines = [ln.strip() for ln in proc.stderr.strip().splitlines() if ln.strip()]
        why = lines[-1] if lines else f"exit status {proc.returncode}"
        raise SchedulerError(
            f"--scheduler {address}: not a Dask scheduler, or not reachable ({why[:200]})"
        )
    info = json.loads(last)
    return ClusterInfo(
        workers=int(info["workers"]),
        threads=int(info["threads"]),
        memory_limits=tuple(float(m) for m in info["memory_limits"]),
    )


#: Seconds a Dask scheduler may take to greet a new connection: its side of the handshake
#: is sent on accept, before it reads anything (distributed.comm.core), so a server that is
#: silent this long (an HTTP server such as the dashboard waits for a request) is not one.
GREETING_S = 8.0


def _check_greets(address: str, *, timeout_s: float) -> None:
    """Fail fast on a ``tcp://HOST:PORT`` that refuses, does not exist, or does not speak
    first as a Dask scheduler does (Dask itself retries a refused connect until its timeout
    and can wait on a silent server forever). Other schemes (``tls://``) are left to the
    probe."""
    import socket
    import struct
    from urllib.parse import urlsplit

    text = address if "://" in address else f"tcp://{address}"
    parts = urlsplit(text)
    if parts.scheme != "tcp":
        return
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise SchedulerError(
            f"--scheduler {address}: expected tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786) or 'local'"
        )
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            sock.settimeout(GREETING_S)
            first = b""
            try:
                while len(first) < 8:
                    more = sock.recv(8 - len(first))
                    if not more:
                        break
                    first += more
            except TimeoutError:
                raise SchedulerError(
                    f"--scheduler {address}: not a Dask scheduler: connected, but it sent "
                    f"nothing within {GREETING_S:g} s (a scheduler answers at once; an HTTP "
                    f"server such as the Dask dashboard, usually port 8787, waits for a "
                    f"request; the scheduler's port is usually 8786)"
                ) from None
            if len(first) < 8:
                raise SchedulerError(
                    f"--scheduler {address}: not a Dask scheduler: it closed the connection"
                )
            # Dask's TCP frames start with the message's size, a native uint64
            # (distributed.comm.tcp); the greeting is one small message
            (size,) = struct.unpack("Q", first)
            if not 0 < size <= GREETING_MAX_BYTES:
                raise SchedulerError(
                    f"--scheduler {address}: not a Dask scheduler: its first bytes are not "
                    f"Dask's protocol (read as a message size: {size:,} bytes)"
                )
    except SchedulerError:
        raise
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        if isinstance(exc, TimeoutError):
            why = f"no connection within {timeout_s:g} s"
        raise SchedulerError(f"--scheduler {address}: cannot connect ({why})") from None


def run_chunks_dask(
    raw: dict,
    chunks: Sequence[int],
    *,
    scheduler: str,
    workers: int,
    on_chunk: Callable[[int, list[dict]], None],
    chunk_fn: ChunkFn = chunk_task,
) -> int:
    """Run ``chunks`` on Dask (``scheduler``: ``"local"`` or an address). Returns 0 (Dask
    reschedules lost chunks itself).

    Raises:
        RuntimeError: dask.distributed is not installed, or a chunk failed.
    """
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise RuntimeError(_NEEDS_DASK) from None
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="20s")
    try:
        futures = [
            client.submit(
                chunk_fn, raw, k, pure=False, key=f"rps3-chunk-{k}-{os.getpid()}-{id(raw):x}"
            )
            for k in chunks
        ]
        index = {f.key: k for f, k in zip(futures, chunks, strict=True)}
        for fut in as_completed(futures):
            k = index[fut.key]
            try:
                rows = fut.result()
            except Exception as exc:
                raise RuntimeError(
                    f"chunk {k} failed on Dask: {type(exc).__name__}: {exc}"
                ) from exc
            on_chunk(k, rows)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return 0


def run_study(
    spec: StudySpec,
    out: str | os.PathLike[str],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: ProgressFn | None = None,
    chunk_fn: ChunkFn = chunk_task,
) -> tuple[ChunkStore, Outcome]:
    """Run every chunk of ``spec`` not yet stored in ``out``; write ``summary.csv``.

    Args:
        spec: the study; out: its output folder (see :mod:`.store`). A spec without
            ``study.chunk`` is run in the chunks ``out`` holds it in, else in
            :func:`auto_chunk` (``store.spec.chunk`` says which).
        workers: worker processes (local or LocalCluster); 1 without a scheduler runs in
            this process.
        scheduler: None (local processes), ``"local"`` (Dask LocalCluster) or a Dask
            scheduler address.
        progress: optional ``progress(runs_done, runs_total)``.
        chunk_fn: the chunk function (tests inject faults here).

    Returns:
        The store and an :class:`Outcome`.

    Raises:
        StoreError: the folder is unusable or holds another study (before any run).
        WorkerLost, RuntimeError: see the executors.
    """
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if spec.chunk_auto:  # the folder's size if it holds the study already
        spec = spec.with_chunk(planned_chunk(spec, out, workers))
    store = ChunkStore(out, spec)
    done = store.done()
    todo = [k for k in range(spec.n_chunks) if k not in done]
    skipped = sum(len(spec.chunk_runs(k)) for k in done)
    state = {"runs": skipped}
    if progress is not None:
        progress(skipped, spec.n_runs)

    def on_chunk(k: int, rows: list[dict]) -> None:
        store.write_chunk(k, rows)
        state["runs"] += len(rows)
        if progress is not None:
            progress(state["runs"], spec.n_runs)

    restarts = 0
    raw = spec.task_raw
    if todo:
        if scheduler is not None:
            restarts = run_chunks_dask(
                raw,
                todo,
                scheduler=scheduler,
                workers=workers,
                on_chunk=on_chunk,
                chunk_fn=chunk_fn,
            )
        elif workers == 1:
            for k in todo:
                on_chunk(k, chunk_fn(raw, k))
        else:
            restarts = run_chunks_local(
                raw, todo, workers=workers, on_chunk=on_chunk, chunk_fn=chunk_fn
            )
    store.write_summary()
    return store, Outcome(
        total_runs=spec.n_runs,
        skipped_runs=skipped,
        ran_runs=spec.n_runs - skipped,
        worker_restarts=restarts,
    )
