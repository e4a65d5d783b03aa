"""Every compiled kernel of a run is served from numba's on-disk cache in the next process
(issue 17, the first run): a kernel that captured a compiled function (numba dispatcher) as a
closure value never was. numba's cache index keys on the pickled closure values, and a
dispatcher pickles with an id drawn anew in each process, so the reference screen (it
captured ``core.fill_kernel``) was compiled again in every ``rps3 simulate``, warm or not
(measured: 3-5 s of a warm run under load)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rps3_mj.model import jit

numba = pytest.importorskip("numba")
ROOT = Path(__file__).resolve().parents[1]

_SCREEN = textwrap.dedent("""
    from rps3_mj import Params
    from rps3_mj.control import references
    from rps3_mj.model import core
    from rps3_mj.studies import scenarios

    ref = scenarios.get("nominal").reference
    assert references.feasibility_errors([(ref, Params(), None)], 1.0) == [None]
    kernel = references._screen_kernel(False)  # the dispatcher the call above used
    print(sum(kernel.stats.cache_hits.values()), sum(kernel.stats.cache_misses.values()))
""")


def test_the_reference_screen_is_loaded_from_the_cache_in_a_new_process(tmp_path) -> None:
    (tmp_path / "screen.py").write_text(_SCREEN)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))

    def hits_misses() -> list[str]:
        return subprocess.run(
            [sys.executable, "screen.py"],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            check=True,
            timeout=600,
        ).stdout.split()

    assert hits_misses() == ["0", "1"]  # an empty cache: compiled
    assert hits_misses() == ["1", "0"]  # the old code: ["0", "1"] again, in every process


def test_a_dispatcher_as_a_closure_value_is_refused() -> None:
    inner = numba.njit(lambda a: a + 1.0)

    def factory(digest: int):
        def kernel(a):
            if digest == 0:
                return a
            return inner(a)

        return kernel

    with pytest.raises(TypeError, match=r"captures the compiled function 'inner'.*cache"):
        jit.compile_cached(factory, (sys.modules[__name__],))
