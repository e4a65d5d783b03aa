import math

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
