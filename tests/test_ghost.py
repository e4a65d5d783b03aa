"""The reference ghost fits the platform: at q = q_ref its drawn silhouette is the platform's
projected outline to a few pixels (inflated along the plate's true normal, 3% in-plane).

The platform's outline is computed independently of the renderer's drawing: the plate mesh's
vertices placed by MuJoCo (geom_xpos, geom_xmat), projected with the camera, convex hull. The
ghost is recoloured opaque magenta (see test_render) and segmented from the raw frame.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from matplotlib.path import Path as PolyPath
from scipy.ndimage import distance_transform_edt
from scipy.spatial import ConvexHull
from test_render import needs_gl, scene  # noqa: F401 (the fixture)

from rps3_mj.mj.loader import load
from rps3_mj.model import kinematics as kin
from rps3_mj.outputs import renderer as render

W, H = 480, 360
#: Allowed mismatch (pixels) between the ghost's silhouette and the platform's outline: the
#: 3% in-plane inflation (~0.34 m from the plate centre -> ~1 cm, ~3 px at this view) plus 1 px
#: of rasterisation and 1 px of edge colour blending (measured: 3.2 px out, 3.0 px uncovered;
#: the old wrong-axis inflation: 47 px out).
TOL_PX = 5.0


def _plate_outline(fr: render.FrameRenderer, body: str) -> np.ndarray:
    """(k, 2) convex hull (col, row) of the projected mesh of ``body``'s plate geom."""
    m, d = fr.model, fr.data(0)
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    g = next(
        g
        for g in range(m.ngeom)
        if m.geom_bodyid[g] == bid and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
    )
    mesh = m.geom_dataid[g]
    v = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
    world = d.geom_xpos[g] + v @ d.geom_xmat[g].reshape(3, 3).T
    px = fr.project(world)
    return px[ConvexHull(px).vertices]


def _mask(poly: np.ndarray) -> np.ndarray:
    cols, rows = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    inside = PolyPath(poly).contains_points(np.column_stack([cols.ravel(), rows.ravel()]))
    return inside.reshape(H, W)


def _silhouette_mismatch(fr: render.FrameRenderer) -> tuple[float, float]:
    """(px the magenta ghost sticks out of the platform outline, px of the outline the ghost
    fails to cover), rendering q = q_ref at a tilted pose."""
    q = kin.full_pose([0.12, -0.08, 0.55], fr.params)
    fr.set_state(0, q, q, np.zeros(3))
    img = fr.render().astype(int)
    ghost = (img[..., 0] > img[..., 1] + 60) & (img[..., 2] > img[..., 1] + 60)
    outline = _mask(_plate_outline(fr, "platform"))
    assert ghost.sum() > 2000 and outline.sum() > 2000  # both well in view
    out_of_outline = distance_transform_edt(~outline)[ghost].max()
    uncovered = distance_transform_edt(~ghost)[outline].max()
    return float(out_of_outline), float(uncovered)


@needs_gl
def test_ghost_silhouette_matches_the_platform_at_zero_error(scene) -> None:  # noqa: F811
    with render.FrameRenderer(scene, width=W, height=H, camera="iso", overlay=False) as fr:
        out_px, uncovered_px = _silhouette_mismatch(fr)
    assert out_px <= TOL_PX, f"ghost sticks out of the platform outline by {out_px:.1f} px"
    assert uncovered_px <= TOL_PX, f"ghost leaves the platform uncovered by {uncovered_px:.1f} px"


@needs_gl
def test_silhouette_check_detects_the_inflation_on_the_wrong_axis(scene) -> None:  # noqa: F811
    """The old mistake: GHOST_INFLATE applied as (x, y, z) while MuJoCo puts the plate normal on
    the mesh's local x, i.e. 60% larger along one in-plane axis."""
    with render.FrameRenderer(scene, width=W, height=H, camera="iso", overlay=False) as fr:
        for g in fr.ghost_scales:
            fr.ghost_scales[g] = render.GHOST_INFLATE.copy()  # inject the wrong axis
        out_px, _ = _silhouette_mismatch(fr)
    assert out_px > 5 * TOL_PX


def test_ghost_scale_puts_the_thickness_factor_on_the_thinnest_axis() -> None:
    np.testing.assert_array_equal(render.ghost_scale([0.02, 0.59, 0.68]), [1.6, 1.03, 1.03])
    np.testing.assert_array_equal(render.ghost_scale([0.6, 0.7, 0.02]), [1.03, 1.03, 1.6])


def test_the_platform_mesh_normal_is_on_local_x() -> None:
    """The fact the fix rests on (MuJoCo 4.0: a mesh is re-oriented to its principal axes)."""
    m = load()
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ghost_plate")
    mesh = m.geom_dataid[g]
    v = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
    ext = v.max(axis=0) - v.min(axis=0)
    assert int(np.argmin(ext)) == 0 and ext[0] == pytest.approx(0.02, rel=1e-6)
