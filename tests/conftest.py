"""Shared fixtures and hypothesis strategies for the workspace."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede importing mujoco

import numpy as np
import pytest
from hypothesis import strategies as st

from rps3_mj import Params

#: Paper's nominal parameters and a variant with Ixx != Iyy (conventions: errors in M45 or in the
#: (Ixx - Iyy) parts of V are invisible when Ixx == Iyy).
PARAMS = {
    "paper": Params(),
    "asym": Params(R=0.45, r=0.25, m_p=30.0, Ixx=3.0, Iyy=6.0, Izz=8.0),
}


@pytest.fixture(params=list(PARAMS), ids=list(PARAMS))
def params(request) -> Params:
    return PARAMS[request.param]


#: The region of x = (phi, theta, Zc) used for properties: tilts up to 0.4 rad (23 deg) at heights
#: 0.4-0.8 m. Measured on a 49x49 grid per height for both PARAMS and Table 1's uncertain column:
#: det J^-1 keeps the sign of the home pose there and cond(J^-1) (angles scaled by r) < 30; the
#: singular surface first appears at tilt 0.375 rad for Zc = 0.25 m and 0.55 rad for Zc = 0.4 m.
TILT, Z_MIN, Z_MAX = 0.4, 0.4, 0.8


def task_points() -> st.SearchStrategy[np.ndarray]:
    return st.tuples(st.floats(-TILT, TILT), st.floats(-TILT, TILT), st.floats(Z_MIN, Z_MAX)).map(
        np.array
    )


def random_tasks(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) random x over the same region as :func:`task_points`."""
    return np.column_stack(
        [rng.uniform(-TILT, TILT, n), rng.uniform(-TILT, TILT, n), rng.uniform(Z_MIN, Z_MAX, n)]
    )
