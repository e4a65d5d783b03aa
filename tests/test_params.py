import math

import numpy as np
import pytest

from rps3_mj import Params


def test_nominal_and_uncertain_columns_of_table_1():
    p, u = Params(), Params.paper_uncertain()
    assert (p.R, p.r, p.m_p, p.Ixx, p.Iyy, p.Izz) == (0.4, 0.3, 50.0, 5.0, 5.0, 10.0)
    assert (u.R, u.r, u.m_p, u.Ixx, u.Iyy, u.Izz) == (0.35, 0.25, 45.0, 4.5, 4.5, 9.0)
    assert p.l_min is None and p.l_max is None
    assert Params.paper_nominal() == p


def test_frozen():
    with pytest.raises(AttributeError):
        Params().R = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("field", ["R", "r", "m_p", "Ixx", "Iyy", "Izz"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_values_name_the_field(field, bad):
    with pytest.raises(ValueError, match=f"Params.{field}"):
        Params(**{field: bad})


def test_triangle_inequality():
    with pytest.raises(ValueError, match=r"Izz.*triangle"):
        Params(Ixx=1.0, Iyy=1.0, Izz=2.5)
    Params(Ixx=1.0, Iyy=1.0, Izz=2.0)  # planar lamina: equality is allowed


def test_stroke_limits():
    with pytest.raises(ValueError, match="l_min"):
        Params(l_min=0.6, l_max=0.5)
    with pytest.raises(ValueError, match="l_max"):
        Params(l_max=-1.0)
    assert Params(l_min=0.3, l_max=0.9).replace(l_max=1.0).l_max == 1.0


@pytest.mark.parametrize(
    "value", [np.float32(50), np.float64(50), np.int64(50), np.int32(50), np.uint8(50), 50]
)
def test_every_real_numpy_scalar_is_accepted_and_stored_as_float(value):
    """issue 17: np.float32(50) and np.int64(50) were refused as 'must be a real number'."""
    p = Params(m_p=value, l_max=np.float32(2.0), g=np.int64(9))
    assert p.m_p == 50.0 and type(p.m_p) is float
    assert type(p.l_max) is float and type(p.g) is float
    assert p == Params(m_p=50.0, l_max=2.0, g=9.0)  # equal and equal hashes: usable as keys
    assert hash(p) == hash(Params(m_p=50.0, l_max=2.0, g=9.0))


@pytest.mark.parametrize(
    "bad", [True, np.bool_(True), 1 + 0j, np.complex128(50), "50", np.array([50.0]), None]
)
def test_bool_complex_strings_and_arrays_are_not_real_numbers(bad):
    with pytest.raises(ValueError, match=r"Params\.m_p must be a real number"):
        Params(m_p=bad)


@pytest.mark.parametrize("bad", [np.float32("nan"), np.float64("inf"), np.int64(-1)])
def test_numpy_nan_inf_and_negative_are_refused(bad):
    with pytest.raises(ValueError, match=r"Params\.m_p must be positive and finite"):
        Params(m_p=bad)
