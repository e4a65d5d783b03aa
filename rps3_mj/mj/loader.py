"""Loading rps3 MJCF files with what MJCF cannot hold (full-precision geometry, loop stiffening)."""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path
from typing import Any, cast

import mujoco
import numpy as np

from rps3_mj.mj.builder import INVWEIGHT_SCALE, build, stiffen_loops
from rps3_mj.mj.index import ModelIndex
from rps3_mj.model.legs import LegParams
from rps3_mj.model.params import Params

__all__ = ["MODEL_DIR", "load", "params_from_model"]


def _default_model_dir() -> Path:
    """``rps3_mj/models`` of an installed wheel (package data, a copy of the repository's
    ``models/``), else the repository's ``models/`` next to the package (a checkout or an
    editable install)."""
    installed = importlib.resources.files("rps3_mj").joinpath("models")
    if installed.is_dir():
        return Path(os.fspath(cast("os.PathLike[str]", installed)))  # installed as files
    return Path(__file__).resolve().parent.parent.parent / "models"


#: The MJCF folder (holds rps3.xml, scene.xml, assets/): the installed package's
#: ``rps3_mj/models`` or the repository's ``models/``; the environment variable ``RPS3_MODELS``
#: overrides it.
MODEL_DIR: Path = Path(os.environ.get("RPS3_MODELS") or _default_model_dir())


def _snap_geometry(model: mujoco.MjModel) -> None:
    """Restore the full-precision mechanism geometry of an rps3 model loaded from XML (in place).

    MuJoCo writes MJCF numbers with 6 significant digits; ``sqrt(3)`` in the 120-degree leg
    positions and the home leg inclination need 16. The loop gaps this leaves (~2e-7 m at
    analytic poses) are pulled shut by the 2 ms constraint stabilisation, which shifts
    instantaneous accelerations by several percent. The exact values follow from numbers the
    XML does hold exactly (R, r, inertia, leg mass, the numeric ``rps3_home_height``): rebuild the
    mechanism at full precision and copy positions, orientations and joint references by name.
    """
    hid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "rps3_home_height")
    if hid < 0:
        raise ValueError(
            "model has no numeric 'rps3_home_height'; regenerate it with validate/make_models.py"
        )
    height = float(model.numeric_data[model.numeric_adr[hid]])
    cyl = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "leg1_cylinder")
    leg_mass = 2.0 * float(model.body_mass[cyl])
    exact = build(
        params_from_model(model),
        leg_mass=leg_mass,
        height=height,
        leg_gravcomp=bool(model.body_gravcomp[cyl] > 0),
        visual=False,
        invweight_scale=None,
    )

    def pairs(kind: Any, count: int) -> list[tuple[int, int]]:
        out = []
        for i in range(count):
            name = mujoco.mj_id2name(exact, kind, i)
            if name:
                j = mujoco.mj_name2id(model, kind, name)
                if j < 0:
                    raise ValueError(f"model lacks {name!r} of the rps3 mechanism")
                out.append((i, j))
        return out

    for i, j in pairs(mujoco.mjtObj.mjOBJ_BODY, exact.nbody):
        for field in (
            "body_pos",
            "body_quat",
            "body_mass",
            "body_ipos",
            "body_iquat",
            "body_inertia",
        ):
            getattr(model, field)[j] = getattr(exact, field)[i]
    for i, j in pairs(mujoco.mjtObj.mjOBJ_SITE, exact.nsite):
        model.site_pos[j] = exact.site_pos[i]
        model.site_quat[j] = exact.site_quat[i]
    for i, j in pairs(mujoco.mjtObj.mjOBJ_JOINT, exact.njnt):
        model.jnt_pos[j] = exact.jnt_pos[i]
        model.jnt_axis[j] = exact.jnt_axis[i]
        n = {0: 7, 1: 4}.get(int(exact.jnt_type[i]), 1)
        a, b = exact.jnt_qposadr[i], model.jnt_qposadr[j]
        model.qpos0[b : b + n] = exact.qpos0[a : a + n]
        model.qpos_spring[b : b + n] = exact.qpos_spring[a : a + n]
    for i, j in pairs(mujoco.mjtObj.mjOBJ_KEY, exact.nkey):
        model.key_qpos[j] = exact.key_qpos[i]
        model.key_ctrl[j] = exact.key_ctrl[i]
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)  # derived constants (invweight0, ...) at the exact qpos0


def load(
    path: str | os.PathLike[str] = MODEL_DIR / "scene_massless.xml",
    *,
    invweight_scale: float = INVWEIGHT_SCALE,
) -> mujoco.MjModel:
    """Load an rps3 MJCF file (``rps3.xml`` or a scene including it) with what MJCF cannot hold.

    Applies, in order: the full-precision geometry (the XML keeps 6 significant digits, see
    ``_snap_geometry``) and the loop stiffening :func:`stiffen_loops`. The result equals
    :func:`~rps3_mj.mj.builder.build` for the same parameters in every quantity the dynamics uses.

    Args:
        path: the XML file; default the repository's ``models/scene_massless.xml`` (the
            paper's massless legs, what this function has always returned; the physical scene
            is ``models/scene.xml``).
        invweight_scale: see :func:`stiffen_loops`.

    Raises:
        FileNotFoundError: ``path`` does not exist (the message says where models/ is looked
            for and how to point elsewhere).
    """
    if not Path(path).is_file():
        raise FileNotFoundError(
            f"MJCF file {os.fspath(path)!r} not found. rps3_mj reads models/ from the repository "
            f"checkout (install it with `pip install -e .` from a clone) or from the folder "
            f"named by the environment variable RPS3_MODELS"
        )
    model = mujoco.MjModel.from_xml_path(os.fspath(path))
    _snap_geometry(model)
    return stiffen_loops(model, invweight_scale)


def _legs_from_model(model: mujoco.MjModel) -> LegParams | None:
    """The legs of an rps3 model: ``None`` for the paper's gravity-compensated near-massless
    legs, else the :class:`LegParams` of bodies ``leg1_cylinder``/``leg1_rod``. Values that are
    the 6-digit MJCF rendering of the defaults give ``LegParams()`` exactly."""
    cyl = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "leg1_cylinder")
    rod = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "leg1_rod")
    if cyl < 0 or rod < 0 or model.body_gravcomp[cyl] > 0:
        return None
    read = LegParams(
        cylinder_mass=float(model.body_mass[cyl]),
        cylinder_com=float(model.body_ipos[cyl, 2]),
        cylinder_inertia_transverse=float(model.body_inertia[cyl, 0]),
        cylinder_inertia_axial=float(model.body_inertia[cyl, 2]),
        rod_mass=float(model.body_mass[rod]),
        rod_com=float(-model.body_ipos[rod, 2]),
        rod_inertia_transverse=float(model.body_inertia[rod, 0]),
        rod_inertia_axial=float(model.body_inertia[rod, 2]),
    )
    default = LegParams()
    fields = default.to_dict()
    if all(float(f"{fields[k]:.6g}") == v or fields[k] == v for k, v in read.to_dict().items()):
        return default
    return read


def params_from_model(model: mujoco.MjModel) -> Params:
    """The :class:`Params` a compiled rps3 model embodies (R, r, m_p, inertia, g, stroke, legs).

    R and r are read from the sites ``base_p1`` and ``platform_b1``, the platform inertia from
    body ``platform`` (whose inertial frame must be its body frame), g from ``opt.gravity``, the
    stroke ``l_min``/``l_max`` from the range of ``leg1_slide`` (None when unlimited) and
    ``legs`` from the leg bodies (None for the paper's gravity-compensated massless legs;
    ``LegParams()`` when the values are its 6-digit MJCF rendering). ``build`` of the result
    gives the same model.
    """
    ix = ModelIndex(model)
    R = float(np.linalg.norm(model.site_pos[ix.base_sites[0]]))
    r = float(np.linalg.norm(model.site_pos[ix.ball_sites[0]]))
    inertia = model.body_inertia[ix.platform]
    if not np.allclose(model.body_iquat[ix.platform], [1.0, 0.0, 0.0, 0.0], atol=1e-12):
        raise ValueError("body 'platform' has a rotated inertial frame; pass params explicitly")
    slide = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "leg1_slide")
    stroke = model.jnt_range[slide].tolist() if model.jnt_limited[slide] else [None, None]
    return Params(
        R=R,
        r=r,
        m_p=float(model.body_mass[ix.platform]),
        Ixx=float(inertia[0]),
        Iyy=float(inertia[1]),
        Izz=float(inertia[2]),
        g=float(-model.opt.gravity[2]),
        l_min=stroke[0],
        l_max=stroke[1],
        legs=_legs_from_model(model),
    )
