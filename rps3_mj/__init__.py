"""rps3_mj: reference, MuJoCo-validated model and control of the 3-RPS parallel manipulator.

Conventions (see README, "Conventions"): SI units, radians; base frame XYZ at the base centre,
Z up, X toward P1; pose q = [Xc, Yc, Zc, phi, theta, psi] with T = Rx(phi) Ry(theta) Rz(psi);
independent coordinates x = (phi, theta, Zc); pseudo-velocity S = leg extension rates.
"""

from rps3_mj import dynamics, kinematics
from rps3_mj.errors import (
    ForwardKinematicsError,
    SimulationDiverged,
    SingularityError,
    WorkspaceError,
)
from rps3_mj.model.legs import LegParams
from rps3_mj.model.params import Params

__all__ = [
    "ForwardKinematicsError",
    "LegParams",
    "Params",
    "SimulationDiverged",
    "SingularityError",
    "WorkspaceError",
    "dynamics",
    "kinematics",
]
__version__ = "0.1.0"
