"""rps3_mj: reference, MuJoCo-validated model and control of the 3-RPS parallel manipulator.

Conventions (see README, "Conventions"): SI units, radians; base frame XYZ at the base centre,
Z up, X toward P1; pose q = [Xc, Yc, Zc, phi, theta, psi] with T = Rx(phi) Ry(theta) Rz(psi);
independent coordinates x = (phi, theta, Zc); pseudo-velocity S = leg extension rates.

The public face (which module is the home of each name, and the old 0.1 spellings kept) is
:mod:`rps3_mj.public`. The package root is the home of :class:`Params`, :class:`LegParams` and
the four errors.
"""

# ``rps3_mj.kinematics`` / ``rps3_mj.dynamics`` as attributes of the package, as in 0.1
from rps3_mj import dynamics, kinematics  # noqa: F401
from rps3_mj.errors import (
    ForwardKinematicsError,
    SimulationDiverged,
    SingularityError,
    WorkspaceError,
)
from rps3_mj.model.legs import LegParams
from rps3_mj.model.params import Params
from rps3_mj.public import ROOT

__all__ = list(ROOT)  # the names whose home is the package root (tests/test_names.py)
del ROOT
__version__ = "0.1.0"
