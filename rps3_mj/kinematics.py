"""Compatibility path: ``rps3_mj.kinematics`` now lives in :mod:`rps3_mj.model.kinematics`.

Every name of the old module keeps working (star-exported or forwarded on access); new code
imports from the new path.
"""

import importlib as _importlib

from rps3_mj.model.kinematics import *  # noqa: F403

_IMPLEMENTATIONS = ("rps3_mj.model.kinematics",)


def __getattr__(name: str) -> object:  # PEP 562: forward every other name (constants, helpers)
    for module in _IMPLEMENTATIONS:
        impl = _importlib.import_module(module)
        if hasattr(impl, name):
            return getattr(impl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
