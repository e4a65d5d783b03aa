"""rps3_mj: reference, MuJoCo-validated model and control of the 3-RPS parallel manipulator.

Conventions (see README, "Conventions"): SI units, radians; base frame XYZ at the base centre,
Z up, X toward P1; pose q = [Xc, Yc, Zc, phi, theta, psi] with T = Rx(phi) Ry(theta) Rz(psi);
independent coordinates x = (phi, theta, Zc); pseudo-velocity S = leg extension rates.

The public face (which module is the home of each name, and the old 0.1 spellings kept) is
:mod:`rps3_mj.public`. The package root is the home of :class:`Params`, :class:`LegParams` and
the four errors; they (and ``rps3_mj.kinematics`` / ``rps3_mj.dynamics``, attributes of the
package as in 0.1) are imported when first used, from the table
:data:`rps3_mj.public.ROOT_SOURCES`: ``import rps3_mj`` itself loads no numerical module.
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the lazy names, for type checkers (= the table: test_interrupt_at_start.py)
    from rps3_mj import dynamics as dynamics
    from rps3_mj import kinematics as kinematics
    from rps3_mj.errors import (
        ForwardKinematicsError,
        SimulationDiverged,
        SingularityError,
        WorkspaceError,
    )
    from rps3_mj.model.legs import LegParams
    from rps3_mj.model.params import Params

#: The names whose home is the package root: rps3_mj.public.ROOT (tests/test_names.py checks).
__all__ = [
    "ForwardKinematicsError",
    "LegParams",
    "Params",
    "SimulationDiverged",
    "SingularityError",
    "WorkspaceError",
]


def __getattr__(name: str) -> Any:
    """A name of :data:`rps3_mj.public.ROOT_SOURCES`, imported from its module when first read
    (then bound here), and ``rps3_mj.__version__`` (no file read at import)."""
    if name == "__version__":
        return _version()
    import importlib

    from rps3_mj.public import ROOT_SOURCES

    source = ROOT_SOURCES.get(name)
    if source is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = importlib.import_module(source)
    value = module if source == f"{__name__}.{name}" else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    from rps3_mj.public import ROOT_SOURCES

    return sorted({*globals(), *ROOT_SOURCES})


def _version() -> str:
    """The package version, defined once in pyproject.toml.

    From a source checkout (``pyproject.toml`` of this project next to the package) that file is
    read: an editable install's metadata keeps the version of the day it was installed. Otherwise
    the installed distribution's metadata; ``"0+unknown"`` when neither exists (a copied tree).
    """
    import importlib.metadata
    import tomllib
    from pathlib import Path

    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    try:
        project = tomllib.loads(pyproject.read_text(encoding="utf-8")).get("project", {})
        if project.get("name") == "rps3_mj":
            return str(project["version"])
    except (OSError, tomllib.TOMLDecodeError, KeyError):
        pass
    try:
        return importlib.metadata.version("rps3_mj")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"
