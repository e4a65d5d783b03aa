"""The one module that touches MuJoCo's C ABI: compiled code calls libmujoco's functions here.

The compiled MuJoCo loop (:mod:`rps3_mj.sim.mujoco_rollout`) calls ``mj_step``,
``mj_kinematics``, ``mj_comPos``, ``mj_comVel`` and ``mj_objectVelocity`` from numba code
through the symbols of the shared library the ``mujoco`` package ships and has loaded. This
module holds everything that depends on MuJoCo's binary interface:

* :func:`library`: finds that library and makes its symbols visible to numba's linker;
* :func:`declare`: the numba externals (module globals ``mj_step`` ..., set on first use;
  globals, not closure values: numba keys its cache on pickled closures, and numba types
  pickle with a per-process type code) and the enum values the kernel passes
  (:data:`OBJ_BODY`, read from ``mujoco.mjtObj``, never a literal);
* :func:`address`: the C address of an ``MjModel`` / ``MjData``. The bindings expose no public
  accessor for it: the private ``_address`` attribute is read here and nowhere else;
* :func:`validated`: whether the running ``mujoco`` is a version this code was validated
  against (:data:`VALIDATED`: the struct layouts and signatures used above). On any other
  version :func:`available` is False after ONE warning, and the callers run the general
  (Python) loop: never a crash, never silently wrong numbers.

Importing this module imports neither numba nor MuJoCo.
"""

from __future__ import annotations

import functools
import glob
import os
import warnings
from typing import Any

__all__ = [
    "OBJ_BODY",
    "SYMBOLS",
    "VALIDATED",
    "address",
    "available",
    "declare",
    "library",
    "validated",
]

#: mujoco versions (prefixes of ``mujoco.__version__``) the compiled loop was validated on:
#: the signatures of :data:`SYMBOLS` and the model/data layout it reads through the bindings.
VALIDATED = ("4.0.",)
#: The C functions the compiled loop calls.
SYMBOLS = ("mj_step", "mj_kinematics", "mj_comPos", "mj_comVel", "mj_objectVelocity")
_PATTERNS = ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll")

# numba externals and enum values, set by declare() (None until then)
mj_step: Any = None
mj_kinematics: Any = None
mj_com_pos: Any = None
mj_com_vel: Any = None
mj_object_velocity: Any = None
#: ``mujoco.mjtObj.mjOBJ_BODY`` (set by :func:`declare`).
OBJ_BODY = -1


@functools.cache
def validated() -> bool:
    """True if the running ``mujoco`` is one of :data:`VALIDATED`; else warns once (the
    compiled MuJoCo loop is then not used)."""
    import mujoco

    version = str(getattr(mujoco, "__version__", "unknown"))
    if version.startswith(VALIDATED):
        return True
    warnings.warn(
        f"rps3_mj: the compiled MuJoCo loop was validated on mujoco "
        f"{', '.join(v + 'x' for v in VALIDATED)}, not {version}: using the general loop",
        RuntimeWarning,
        stacklevel=2,
    )
    return False


@functools.cache
def library() -> str | None:
    """Path of the MuJoCo shared library the ``mujoco`` package uses, made visible to numba's
    linker (``llvmlite.binding.load_library_permanently``); None if it cannot be found or
    lacks one of :data:`SYMBOLS`."""
    import ctypes

    import mujoco

    folder = os.path.dirname(mujoco.__file__)
    paths = sorted(p for pat in _PATTERNS for p in glob.glob(os.path.join(folder, pat)))
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
            if not all(hasattr(lib, s) for s in SYMBOLS):
                continue
            import llvmlite.binding as ll

            ll.load_library_permanently(path)
        except OSError:
            continue
        return path
    return None


def available() -> bool:
    """True when compiled code may call MuJoCo here: a validated version whose shared library
    exposes :data:`SYMBOLS`."""
    return validated() and library() is not None


def declare() -> None:
    """Set the numba externals of :data:`SYMBOLS` and the enum values (idempotent)."""
    import mujoco
    from numba.core import types

    g = globals()
    vp = types.intp  # mjModel*, mjData*, mjtNum* as addresses (the same ABI as a pointer)
    for name, symbol in (
        ("mj_step", "mj_step"),
        ("mj_kinematics", "mj_kinematics"),
        ("mj_com_pos", "mj_comPos"),
        ("mj_com_vel", "mj_comVel"),
    ):
        g[name] = types.ExternalFunction(symbol, types.void(vp, vp))
    # void mj_objectVelocity(const mjModel*, const mjData*, int objtype, int objid,
    #                        mjtNum res[6], int flg_local)
    g["mj_object_velocity"] = types.ExternalFunction(
        "mj_objectVelocity", types.void(vp, vp, types.int32, types.int32, vp, types.int32)
    )
    g["OBJ_BODY"] = int(mujoco.mjtObj.mjOBJ_BODY)


def address(obj: Any) -> int:
    """The C address of a ``mujoco.MjModel`` or ``mujoco.MjData`` (its ``mjModel*`` /
    ``mjData*``). The bindings' private ``_address`` is the only way to it (no public
    accessor in mujoco 4.0); this is its one use."""
    return int(obj._address)
