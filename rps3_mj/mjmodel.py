"""Compatibility path: ``rps3_mj.mjmodel`` now lives in :mod:`rps3_mj.mj.builder`, :mod:`rps3_mj.mj.loader`, :mod:`rps3_mj.mj.index`, :mod:`rps3_mj.mj.state`, :mod:`rps3_mj.mj.analysis`.

Every name of the old module keeps working (star-exported or forwarded on access); new code
imports from the new path.
"""

import importlib as _importlib

from rps3_mj.mj.analysis import *  # noqa: F403
from rps3_mj.mj.builder import *  # noqa: F403
from rps3_mj.mj.index import *  # noqa: F403
from rps3_mj.mj.loader import *  # noqa: F403
from rps3_mj.mj.state import *  # noqa: F403

_IMPLEMENTATIONS = (
    "rps3_mj.mj.builder",
    "rps3_mj.mj.loader",
    "rps3_mj.mj.index",
    "rps3_mj.mj.state",
    "rps3_mj.mj.analysis",
)


def __getattr__(name: str):  # PEP 562: forward every other name (constants, helpers)
    for module in _IMPLEMENTATIONS:
        impl = _importlib.import_module(module)
        if hasattr(impl, name):
            return getattr(impl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
