"""Where a first ``rps3 simulate`` spends its time: numba's compile, kernel by kernel.

Runs the bare ``rps3 simulate`` (nominal, SMC + FL, MuJoCo, 10 s) in a fresh process with an
empty numba cache (``NUMBA_CACHE_DIR`` in a new temporary folder) and numba's event API
listening (``numba.core.event``: ``numba:compile`` per compiled function, ``numba:llvm_lock``
for the time inside LLVM), then the same command warm (the cache it filled), in one run.

Printed: the cold and warm wall and CPU times; the compile CPU of every top-level compile (a
kernel or a function first compiled outside any other), split into numba's own work (bytecode
analysis, type inference, lowering to LLVM IR, in Python) and LLVM's (optimisation and machine
code); and the bound that the ``cold_start`` goal of ``validate/bench.py`` (cold <= 2.5x warm)
meets: even the whole compile split perfectly over every core gives
``cold >= warm + compile CPU / cores``. Times are CPU seconds of the compiling thread
(``time.thread_time``): the MuJoCo runs of one law simulate on their own thread while the next
law's kernel compiles, and their CPU is not the compile's.

Never imported by the tests (no timing assertions).

Usage: ``python validate/bench_cold_start.py [--top 12]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GOAL = 2.5  # validate/bench.py cold_start: cold <= 2.5x warm

#: The child: rps3 simulate with a listener on numba's compile and LLVM events, per thread
#: (numba compiles under one global lock, so one thread's events nest and never interleave).
_CHILD = r"""
import json, resource, sys, threading, time
from numba.core import event

local = threading.local()
top = []

def stack():
    if not hasattr(local, "s"):
        local.s = []
    return local.s

class Compile(event.Listener):
    def on_start(self, e):
        stack().append([time.thread_time(), 0.0])

    def on_end(self, e):
        t0, llvm = stack().pop()
        cpu = time.thread_time() - t0
        if stack():
            stack()[-1][1] += llvm
            return
        disp = (e.data or {}).get("dispatcher")
        fn = getattr(disp, "py_func", None)
        name = getattr(fn, "__qualname__", None) or type(disp).__name__
        cells = dict(zip(getattr(fn, "__code__", None) and fn.__code__.co_freevars or (),
                         [c.cell_contents for c in getattr(fn, "__closure__", None) or ()]))
        if callable(cells.get("law")):  # a control period's kernel: name its law
            name += f" [{cells['law'].__name__}]"
        top.append({"name": name, "module": getattr(fn, "__module__", ""), "cpu": cpu,
                    "llvm": llvm})

class Llvm(event.Listener):
    def on_start(self, e):
        local.t_llvm = time.thread_time()

    def on_end(self, e):
        d = time.thread_time() - local.t_llvm
        if stack():
            stack()[-1][1] += d

event.register("numba:compile", Compile())
event.register("numba:llvm_lock", Llvm())
from rps3_mj.cli import main
t0 = time.perf_counter()
rc = main(["simulate", "--out", sys.argv[1], "--no-progress"])
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_SELF)
with open(sys.argv[2], "w", encoding="utf-8") as f:
    json.dump({"rc": rc, "wall": wall, "cpu": ru.ru_utime + ru.ru_stime, "top": top}, f)
"""


def _run(tmp: Path, k: int, env: dict[str, str]) -> dict:
    report = tmp / f"report{k}.json"
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", _CHILD, str(tmp / f"out{k}"), str(report)],
        cwd=tmp,
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    out = json.loads(report.read_text(encoding="utf-8"))
    out["process_wall"] = time.perf_counter() - t0
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=12, help="kernels listed (default 12)")
    args = ap.parse_args(argv)
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "numba_cache").mkdir()
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "numba_cache"), PYTHONPATH=str(ROOT))
        cold = _run(tmp, 0, env)
        warm = min((_run(tmp, k, env) for k in (1, 2)), key=lambda r: r["process_wall"])
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"rps3 simulate, fresh processes, load {load} on {cores} cores")
    for label, r in (("cold", cold), ("warm", warm)):
        print(f"  {label}: {r['process_wall']:6.1f} s wall, {r['cpu']:6.1f} s CPU")
    top = sorted(cold["top"], key=lambda r: -r["cpu"])
    compile_cpu = sum(r["cpu"] for r in top)
    llvm_cpu = sum(r["llvm"] for r in top)
    print(
        f"compile: {compile_cpu:.1f} s CPU in {len(top)} top-level compiles "
        f"(numba {compile_cpu - llvm_cpu:.1f} s, LLVM {llvm_cpu:.1f} s)"
    )
    print(f"  {'CPU s':>6} {'LLVM s':>6}  kernel")
    for r in top[: args.top]:
        print(f"  {r['cpu']:6.2f} {r['llvm']:6.2f}  {r['module']}.{r['name']}")
    rest = top[args.top :]
    if rest:
        print(
            f"  {sum(r['cpu'] for r in rest):6.2f} {sum(r['llvm'] for r in rest):6.2f}  "
            f"the other {len(rest)}"
        )
    w = warm["process_wall"]
    bound = (w + compile_cpu / cores) / w
    print(
        f"bound: the compile split perfectly over {cores} cores gives cold >= "
        f"{w:.1f} + {compile_cpu:.1f} / {cores} s = {bound:.2f}x warm; the goal "
        f"{GOAL:g}x needs compile <= {(GOAL - 1) * w * cores:.1f} s CPU on {cores} cores"
    )
    print(f"measured: cold_start {cold['process_wall'] / w:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
