"""Compiling kernels with numba: the one place that knows numba's cache rules.

numba's on-disk cache (``cache=True``) is keyed on the source file of the compiled function
(its modification time and size) and on the function's bytecode and closure values; it does
NOT see a change in a jitable helper that lives in ANOTHER file. A kernel that calls the
physics core (:func:`rps3_mj.model.core.fill_kernel`) from another module would then load
stale machine code after the core changed. :func:`compile_cached` closes that hole: the
kernel is built by a factory that receives a digest of every source file it depends on as a
closure value, so a changed dependency is a cache miss (recompile), never stale code.

Importing this module does not import numba.

Example::

    def _factory(digest):
        def loop(a, out):
            if digest == 0:        # reference the digest: it must be a closure value
                return
            ...
        return loop

    kernel = jit.compile_cached(_factory, (core, this_module))   # a numba dispatcher
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import inspect
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["cache_is_fresh", "compile_cached", "register", "source_digest"]


@functools.cache
def _file_digest(path: str) -> bytes:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).digest()


def source_digest(modules: Sequence[ModuleType]) -> int:
    """A positive 62-bit integer digest of the source files of ``modules`` (their bytes)."""
    h = hashlib.sha256()
    for mod in modules:
        path = inspect.getsourcefile(mod)
        if path is None:  # pragma: no cover - modules always come from .py files here
            raise ValueError(f"no source file for module {mod.__name__}")
        h.update(_file_digest(path))
    return int.from_bytes(h.digest()[:8], "little") >> 2 or 1


#: Functions already registered in this process (see :func:`register`).
_REGISTERED: set[Callable[..., Any]] = set()


def register(functions: Sequence[Callable[..., Any]], *, llvm_inline: bool = False) -> None:
    """Make plain Python kernel helpers callable from compiled code (numba's
    ``register_jitable``; they stay plain Python for the numpy path).

    Each function is registered once per process: every ``register_jitable`` call makes a
    new numba overload template with an empty cache of compiled signatures, so registering
    the core's kernel again for each compiled caller compiled it again for each (three times
    in one ``rps3 simulate``, about 6 s of CPU each). ``llvm_inline=True`` (numba's
    ``forceinline``: LLVM ``alwaysinline``) has LLVM inline them into their callers: no call
    boundary (argument records and array references passed per call) for small functions on
    a hot path, and each function is still typed once (numba's own IR inlining,
    ``inline="always"``, types the inlined code again in every caller: twice the compile
    time of the core and of every kernel after the first)."""
    from numba.extending import register_jitable

    for fn in functions:
        if fn not in _REGISTERED:
            if llvm_inline:
                register_jitable(forceinline=True)(fn)
            else:
                register_jitable(fn)
            _REGISTERED.add(fn)


def compile_cached(
    factory: Callable[..., Callable[..., Any]],
    deps: Sequence[ModuleType],
    *,
    parallel: bool = False,
    args: Sequence[Any] = (),
) -> Any:
    """``numba.njit(cache=True, nogil=True, error_model="numpy")`` of ``factory(digest)``,
    ``digest = source_digest(deps)``: the compiled function is recompiled (not loaded from
    numba's cache) whenever one of the ``deps`` source files changed. ``deps`` must include
    every module whose jitable helpers the kernel calls, and the factory's own module.
    ``parallel=True`` compiles with numba's ``prange`` support (``parallel=True``). ``args``
    are passed to the factory after the digest (closure values too, e.g. the jitable
    functions a generic kernel calls: part of numba's cache key).

    The kernel's closure values must pickle the same in every process (numba's cache index
    keys on them): a compiled function (numba dispatcher) captured as a closure value is
    refused (``TypeError``); pass its Python function (``py_func``) or call it through its
    module, which numba resolves when compiling."""
    import numba
    from numba.core.dispatcher import Dispatcher

    fn = factory(source_digest(deps), *args)
    for name, cell in zip(fn.__code__.co_freevars, fn.__closure__ or (), strict=True):
        if isinstance(cell.cell_contents, Dispatcher):
            # numba's cache index keys on the pickled closure values, and a dispatcher
            # pickles with an id drawn anew in each process: never served from the cache
            raise TypeError(
                f"{fn.__qualname__} captures the compiled function {name!r} as a closure "
                "value: numba's on-disk cache would miss in every new process; call it "
                "through its module (e.g. core.fill_kernel) instead"
            )
    if parallel:
        kernel = numba.njit(cache=True, nogil=True, parallel=True, error_model="numpy")(fn)
    else:
        kernel = numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    _drop_unreadable_index(kernel)
    return kernel


def _drop_unreadable_index(kernel: Any) -> None:
    """numba unpickles a kernel's cache index BEFORE it checks that the index belongs to this
    source: an index left by another version of the package whose record types no longer
    exist (a renamed NamedTuple) raises AttributeError on the first call instead of being a
    cache miss (seen after renaming a record of rps3_mj.sim.period). Such an index is deleted
    here, so the kernel compiles. Reads numba's cache internals defensively: when they are not
    there (another numba), nothing is done."""
    impl = getattr(getattr(kernel, "_cache", None), "_cache_file", None)
    path = getattr(impl, "_index_path", None)
    load = getattr(impl, "_load_index", None)
    if path is None or load is None:
        return
    try:
        load()
    except Exception:  # noqa: BLE001 - any failure to read it: the index is unusable
        with contextlib.suppress(OSError):
            os.remove(path)


def _cache_dirs(source: str) -> list[Path]:
    """Where numba keeps the on-disk cache of functions defined in ``source`` (numba's cache
    locators, in its order): ``$NUMBA_CACHE_DIR/<folder>_<sha1 of the folder>`` when that is
    set, else ``__pycache__`` beside the file, else the user-wide ``~/.cache/numba/...``."""
    folder = os.path.dirname(os.path.abspath(source))
    sub = f"{os.path.basename(folder)}_{hashlib.sha1(folder.encode()).hexdigest()}"
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return [Path(env) / sub]
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba" / sub
    return [Path(folder) / "__pycache__", user]


def cache_is_fresh(kernel_source: str, deps: Sequence[str] = ()) -> bool:
    """Whether numba's cache holds kernels of the module file ``kernel_source`` written after
    that file and every file of ``deps`` last changed (the files' paths), i.e. whether the
    next run will most likely load them instead of compiling (seconds to tens of seconds).
    A file-system check that does not import numba (fast enough for a first-run notice); a
    heuristic, not a guarantee: numba itself decides by the sources' content."""
    stem = os.path.splitext(os.path.basename(kernel_source))[0]
    try:
        changed = max(os.stat(f).st_mtime for f in (kernel_source, *deps))
    except OSError:
        return False
    for folder in _cache_dirs(kernel_source):
        try:
            index = [p.stat().st_mtime for p in folder.glob(f"{stem}.*.nbi")]
        except OSError:
            continue
        if index and max(index) >= changed:
            return True
    return False
