"""Compatibility path: ``rps3_mj.simulate`` now lives in :mod:`rps3_mj.sim.loop`, :mod:`rps3_mj.sim.plants`.

Every name of the old module keeps working (star-exported or forwarded on access); new code
imports from the new path.
"""

import importlib as _importlib

from rps3_mj.sim.loop import *  # noqa: F403
from rps3_mj.sim.plants import *  # noqa: F403

_IMPLEMENTATIONS = (
    "rps3_mj.sim.loop",
    "rps3_mj.sim.plants",
)


def __getattr__(name: str):  # PEP 562: forward every other name (constants, helpers)
    for module in _IMPLEMENTATIONS:
        impl = _importlib.import_module(module)
        if hasattr(impl, name):
            return getattr(impl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
