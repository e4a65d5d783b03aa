"""A numba cache index left by another version of a kernel's module, whose record type no
longer exists (a renamed NamedTuple, same source lines), is a cache miss, not a crash
(rps3_mj.model.jit.compile_cached; numba unpickles the index before checking its source)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SOURCE = """
from typing import NamedTuple

from rps3_mj.model import jit


class {name}(NamedTuple):
    a: float


def _factory(digest):
    def kernel(r):
        if digest == 0:
            return 0.0
        return r.a + 1.0

    return kernel


def run():
    import sys

    k = jit.compile_cached(_factory, (sys.modules[__name__],))
    return k({name}(1.0))
"""


def test_an_index_with_a_type_that_no_longer_exists_is_a_miss(tmp_path: Path) -> None:
    mod = tmp_path / "stale_kernel.py"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(tmp_path))
    env["PYTHONPATH"] += os.pathsep + os.environ.get("PYTHONPATH", "")
    code = "import stale_kernel; print(stale_kernel.run())"
    for name in ("Outputs", "Recording"):  # the second version renames the record
        mod.write_text(SOURCE.format(name=name))
        proc = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout.strip() == "2.0"
