"""Legs with mass: LegParams (defaults from the committed meshes) and the extended dynamics."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rps3_mj import LegParams, Params
from rps3_mj.model import legs as L

ROOT = Path(__file__).resolve().parents[1]
STL = ROOT / "models" / "assets" / "leg_cylinder.stl"


# ----------------------------------------------------------------------------------------------
# LegParams
def test_defaults_are_the_committed_mesh_in_solid_aluminium():
    """LegParams() = trimesh mass properties of models/assets/leg_cylinder.stl at 2700 kg/m^3."""
    from_stl = LegParams.from_meshes(mesh=STL)
    for f in dataclasses.fields(LegParams):
        # the STL stores float32 vertices: ~1e-7 relative on volumes and inertias
        assert getattr(from_stl, f.name) == pytest.approx(getattr(LegParams(), f.name), rel=1e-6), f.name
    # the in-memory mesh reproduces the hard-coded defaults exactly (same floating-point path)
    assert LegParams.from_meshes() == LegParams()


def test_defaults_against_closed_forms_of_a_solid_cylinder():
    """A 24-gon prism: volume = (24 sin(2 pi/24) / (2 pi)) pi r^2 h; inertias of a solid
    cylinder with the polygon's second moment (r^2/2 -> 24-gon factor, within 2 %)."""
    p = LegParams()
    k = 24 * math.sin(2 * math.pi / 24) / (2 * math.pi)
    h = L.CYLINDER_LENGTH
    for body, radius in (("cylinder", L.CYLINDER_RADIUS), ("rod", L.ROD_RADIUS)):
        m = getattr(p, f"{body}_mass")
        # polygon area formula is exact: only rounding
        assert m == pytest.approx(L.DENSITY * k * math.pi * radius**2 * h, rel=1e-12)
        assert getattr(p, f"{body}_com") == pytest.approx(h / 2, rel=1e-12)
        # the polygon's polar moment differs from the circle's by < 2 % for 24 sections
        assert getattr(p, f"{body}_inertia_axial") == pytest.approx(0.5 * m * radius**2, rel=2e-2)
        assert getattr(p, f"{body}_inertia_transverse") == pytest.approx(
            m * (3 * radius**2 + h**2) / 12, rel=2e-2)
    assert p.mass == pytest.approx(2.106, abs=1e-3)


def test_scaling():
    p = LegParams()
    s = p.scaled(2.0)
    assert s.cylinder_mass == 2 * p.cylinder_mass and s.rod_inertia_axial == 2 * p.rod_inertia_axial
    assert s.cylinder_com == p.cylinder_com and s.rod_com == p.rod_com
    assert p.with_mass(3.0).mass == pytest.approx(3.0, rel=1e-15)
    assert p.scaled(0.0).mass == 0.0
    with pytest.raises(ValueError, match="factor"):
        p.scaled(-1.0)
    with pytest.raises(ValueError, match="massless"):
        p.scaled(0.0).with_mass(1.0)


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(LegParams)])
def test_bad_values_name_the_field(field):
    with pytest.raises(ValueError, match=f"LegParams.{field}"):
        LegParams(**{field: math.nan})
    if "com" not in field:  # centre-of-mass distances may be negative (behind the pivot)
        with pytest.raises(ValueError, match=f"LegParams.{field}"):
            LegParams(**{field: -1.0})


def test_triangle_inequality_and_params_field():
    with pytest.raises(ValueError, match="rod_inertia_axial.*triangle"):
        LegParams(rod_inertia_transverse=1e-3, rod_inertia_axial=3e-3)
    with pytest.raises(ValueError, match="Params.legs must be a LegParams"):
        Params(legs={"rod_mass": 1.0})  # type: ignore[arg-type]
    assert Params().legs is None  # the paper's massless legs
    p = Params(legs=LegParams())
    assert p.replace(m_p=40.0).legs == LegParams()
    assert p.to_dict()["legs"]["rod_mass"] == LegParams().rod_mass
    hash(p)  # frozen, usable as a cache key


def test_from_meshes_rejects_bad_input():
    import trimesh

    with pytest.raises(ValueError, match="density"):
        LegParams.from_meshes(density=0.0)
    open_tube = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=8)
    open_tube.update_faces(np.arange(len(open_tube.faces)) > 3)  # punch a hole
    with pytest.raises(ValueError, match="watertight"):
        LegParams.from_meshes(mesh=open_tube)
