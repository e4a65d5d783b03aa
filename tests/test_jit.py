"""rps3_mj.model.jit: a kernel compiled with compile_cached is recompiled, not loaded stale from
numba's cache, when a file it depends on changes (numba itself only watches the kernel's own
file), and the compiled control law equals the numpy one bit for bit."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rps3_mj import Params
from rps3_mj.control import controllers as C
from rps3_mj.control.references import ReferenceSample
from rps3_mj.model import core

pytest.importorskip("numba")

_KERNEL = textwrap.dedent("""
    import sys
    import numba, numpy as np
    import dep
    from rps3_mj.model import jit

    def factory(digest):
        def f(a):
            if digest == 0:
                return -1.0
            return a.sum() * dep.SCALE
        return f

    k = jit.compile_cached(factory, (dep, sys.modules[__name__]))
    print(k(np.ones(3)), sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values()))
""")


def _run(tmp_path) -> list[str]:
    out = subprocess.run(
        [sys.executable, "kern.py"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
        env={
            "NUMBA_CACHE_DIR": str(tmp_path / "c"),
            "PYTHONPATH": str(tmp_path),
            "PATH": "/usr/bin:/bin",
        },
    )
    return out.stdout.split()


def test_changed_dependency_recompiles(tmp_path):
    (tmp_path / "kern.py").write_text(_KERNEL)
    (tmp_path / "dep.py").write_text("SCALE = 2.0\n")
    assert _run(tmp_path) == ["6.0", "0", "1"]  # compiled
    assert _run(tmp_path) == ["6.0", "1", "0"]  # loaded from the cache
    (tmp_path / "dep.py").write_text("SCALE = 3.0\n")
    # numba alone would load the stale 6.0 here (the kernel file did not change)
    assert _run(tmp_path) == ["9.0", "0", "1"]


def test_compiled_law_equals_numpy_law():
    rng = np.random.default_rng(3)
    p = Params()
    x = np.array([0.05, -0.03, 0.25]) + rng.normal(size=(50, 3)) * 0.02
    xd = rng.normal(size=(50, 3)) * 0.1
    ref = ReferenceSample(np.array([0.0, 0.01, 0.24]), np.zeros(3), np.full(3, 0.1))
    for c in (
        C.SlidingModeController(
            p, C.SMCGains(gamma=5, eta=2, beta=20, eps=1, boundary=0.1, switching="saturation")
        ),
        C.FeedbackLinearization(p, C.FLGains(kp=100.0, kd=20.0)),
    ):
        for X, XD in ((x, xd), (x[0], xd[0])):
            a = c.compute(0.0, C.TaskState(X, XD), ref)
            with core.backend("numpy"):
                b = c.compute(0.0, C.TaskState(X, XD), ref)
            for name in ("F", "e", "e_dot", "s", "xdd_star", "S_dot_star"):
                # the same source executed twice: equal to the bit (NaN s of FL included)
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


_COMPILE_COUNT = textwrap.dedent("""
    import numpy as np
    from numba.core import event
    names = []

    class Count(event.Listener):
        def on_start(self, ev):
            names.append(getattr(ev.data["dispatcher"].py_func, "__qualname__", ""))

        def on_end(self, ev):
            pass

    event.register("numba:compile", Count())
    from rps3_mj.control import controllers as C
    from rps3_mj.control.references import ReferenceSample
    from rps3_mj.model import core
    from rps3_mj.model.params import Params

    # two kinds of compiled caller of the core: the compiled control law (the core nested in
    # a jitable inside its loop) and the core's own top-level batch loop
    ref = ReferenceSample(np.array([0.0, 0.01, 0.24]), np.zeros(3), np.zeros(3))
    state = C.TaskState(np.array([0.0, 0.0, 0.25]), np.zeros(3))
    C.FeedbackLinearization(Params(), C.FLGains(kp=100.0, kd=20.0)).compute(0.0, state, ref)
    core.fill(core.model(Params()), np.array([0.0, 0.0, 0.5]), np.zeros(3), task=True)
    print(names.count("_fill"))
""")


def test_the_core_is_compiled_once_for_all_its_callers(tmp_path):
    """An empty numba cache: the core kernel (~6 s of CPU) is compiled once although a
    top-level loop and a nested control law call it (as a register_jitable overload it was
    compiled for each: numba keys an overload's code on the caller's compile flags)."""
    (tmp_path / "count.py").write_text(_COMPILE_COUNT)
    out = subprocess.run(
        [sys.executable, "count.py"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
        env={
            "NUMBA_CACHE_DIR": str(tmp_path / "c"),
            "PYTHONPATH": str(Path(core.__file__).resolve().parents[2]),
            "PATH": "/usr/bin:/bin",
        },
        timeout=900,
    )
    assert out.stdout.split()[-1] == "1", out.stdout + out.stderr
