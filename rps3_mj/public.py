"""The public face of :mod:`rps3_mj`: one home per public object, and the old spellings kept.

**Homes.** Every public object is spelled ``<module>.<name>`` for exactly one module of
:data:`MODULES`, the one that defines it and lists it in ``__all__``; the API reference documents
it there. The package root is the home of the six names almost every user needs (:data:`ROOT`):
``from rps3_mj import Params, LegParams, WorkspaceError``, imported when first used
(:data:`ROOT_SOURCES`). The subpackage ``__init__`` modules
export nothing.

**Old spellings.** The README of version 0.1 documented some names under top-level modules that
now live in the layered subpackages (``rps3_mj.kinematics.full_pose`` is
``rps3_mj.model.kinematics.full_pose``). Code written against it keeps working:
:data:`OLD_SPELLINGS` names, for each such module, exactly the names it still exports and their
home; the module binds them with :func:`export`. Nothing else is forwarded (no private name, no
other attribute); new code imports from the home. ``tests/test_names.py`` checks all of this.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["MODULES", "OLD_SPELLINGS", "ROOT", "ROOT_SOURCES", "export"]

#: The names whose one spelling is ``rps3_mj.<name>``.
ROOT = (
    "ForwardKinematicsError",
    "LegParams",
    "Params",
    "SimulationDiverged",
    "SingularityError",
    "WorkspaceError",
)

#: What the package root offers and where it is defined: each name of :data:`ROOT` -> the module
#: that defines it, and the old (0.1) modules ``rps3_mj.kinematics`` / ``rps3_mj.dynamics``,
#: attributes of the package as in 0.1 (-> themselves). :mod:`rps3_mj` imports each on first
#: use (PEP 562), so ``import rps3_mj`` loads no numerical module: the ``rps3`` command installs
#: its signal handlers before numpy, numba or MuJoCo start loading.
ROOT_SOURCES: dict[str, str] = {
    "ForwardKinematicsError": "rps3_mj.errors",
    "LegParams": "rps3_mj.model.legs",
    "Params": "rps3_mj.model.params",
    "SimulationDiverged": "rps3_mj.errors",
    "SingularityError": "rps3_mj.errors",
    "WorkspaceError": "rps3_mj.errors",
    "dynamics": "rps3_mj.dynamics",
    "kinematics": "rps3_mj.kinematics",
}

#: The public modules, by layer (lowest first); each object is in the ``__all__`` of one of them.
#: ``rps3_mj.errors`` and ``rps3_mj.model.params`` define names of :data:`ROOT` and are not homes.
MODULES = (
    "rps3_mj",
    "rps3_mj.public",
    "rps3_mj.inputs",
    "rps3_mj.files",
    "rps3_mj.model.legs",
    "rps3_mj.model.kinematics",
    "rps3_mj.model.dynamics",
    "rps3_mj.model.task_dynamics",
    "rps3_mj.model.core",
    "rps3_mj.model.checks",
    "rps3_mj.model.jit",
    "rps3_mj.mj.builder",
    "rps3_mj.mj.loader",
    "rps3_mj.mj.index",
    "rps3_mj.mj.state",
    "rps3_mj.mj.analysis",
    "rps3_mj.mj.native",
    "rps3_mj.control.controllers",
    "rps3_mj.control.law",
    "rps3_mj.control.integral_action",
    "rps3_mj.control.pid",
    "rps3_mj.control.super_twisting",
    "rps3_mj.control.references",
    "rps3_mj.sim.loop",
    "rps3_mj.sim.batch",
    "rps3_mj.sim.status",
    "rps3_mj.sim.rk4",
    "rps3_mj.sim.period",
    "rps3_mj.sim.plants",
    "rps3_mj.sim.effort",
    "rps3_mj.sim.effects",
    "rps3_mj.sim.results",
    "rps3_mj.sim.scenario",
    "rps3_mj.sim.lockstep",
    "rps3_mj.sim.analytic_rollout",
    "rps3_mj.sim.mujoco_rollout",
    "rps3_mj.studies.statistics",
    "rps3_mj.studies.tuning",
    "rps3_mj.studies.scenarios",
    "rps3_mj.studies.paper",
    "rps3_mj.studies.leg_mass",
    "rps3_mj.studies.model_vs_mujoco",
    "rps3_mj.studies.sampled_loop",
    "rps3_mj.studies.robustness.spec",
    "rps3_mj.studies.robustness.sampling",
    "rps3_mj.studies.robustness.sensing",
    "rps3_mj.studies.robustness.runs",
    "rps3_mj.studies.robustness.execute",
    "rps3_mj.studies.robustness.store",
    "rps3_mj.studies.robustness.summary",
    "rps3_mj.studies.robustness.worst_case",
    "rps3_mj.studies.robustness.builtin",
    "rps3_mj.studies.robustness.claims",
    "rps3_mj.outputs.plots",
    "rps3_mj.outputs.paper_figures",
    "rps3_mj.outputs.paper_tables",
    "rps3_mj.outputs.sweep_figures",
    "rps3_mj.outputs.sweep_report",
    "rps3_mj.outputs.plot_worker",
    "rps3_mj.outputs.progress",
    "rps3_mj.outputs.latex",
    "rps3_mj.outputs.report",
    "rps3_mj.outputs.gl_backend",
    "rps3_mj.outputs.episodes",
    "rps3_mj.outputs.renderer",
    "rps3_mj.outputs.encoder",
    "rps3_mj.outputs.video",
    "rps3_mj.outputs.viewer",
    "rps3_mj.cli",
    "rps3_mj.cli.argtypes",
    "rps3_mj.cli.formats",
    "rps3_mj.cli.session",
    "rps3_mj.cli.simulate",
    "rps3_mj.cli.render",
    "rps3_mj.cli.sweep",
    "rps3_mj.cli.view",
    "rps3_mj.cli.report",
)

_KINEMATICS = (
    "LEG_ANGLES", "X_INDEX", "X_NAMES", "X_UNITS", "ball_accelerations", "ball_positions",
    "ball_velocities", "base_points", "body_rate_matrix", "check_pose", "check_workspace",
    "constraint_jacobian", "constraint_residual", "euler_angles", "euler_rate_bias",
    "euler_rate_matrix", "forward_kinematics", "full_pose", "full_pose_accelerations",
    "full_pose_rates", "home_pose", "inverse_jacobian", "leg_accelerations", "leg_jacobian",
    "leg_lengths", "leg_rates", "leg_unit_vectors", "leg_vectors", "natural_complement",
    "natural_complement_rate", "plane_constraint_jacobian", "platform_points",
    "reachability_bound", "revolute_axes", "rotation", "task_from_legs", "task_jacobian",
)  # fmt: skip
_DYNAMICS = (
    "bias_forces", "energy", "forward_dynamics", "inverse_dynamics", "lagrangian_model",
    "mass_matrix", "pose_accelerations", "reduced_model",
)  # fmt: skip
_PAPER = (
    "DETAILS", "QUICK_DURATION", "SCENARIO_LABELS", "STATEMENTS", "Case", "CaseMetrics",
    "ClaimCheck", "Reproduction", "believed_error", "case_metrics", "check_claims", "reproduce",
    "run_case", "run_cases", "scenario", "standard_cases",
)  # fmt: skip

#: Old (0.1) module -> {home module: names}: what each old spelling still exports. The README of
#: 0.1 documented ``rps3_mj.kinematics``, ``rps3_mj.dynamics`` and ``rps3_mj.reproduction`` as
#: whole modules (their public names are kept), and of the others the names listed here.
OLD_SPELLINGS: dict[str, dict[str, tuple[str, ...]]] = {
    "rps3_mj.kinematics": {"rps3_mj.model.kinematics": _KINEMATICS},
    "rps3_mj.dynamics": {"rps3_mj.model.dynamics": _DYNAMICS},
    "rps3_mj.mjmodel": {
        "rps3_mj.mj.builder": (
            "PHYSICAL_CTRLRANGE",
            "build",
            "build_spec",
            "hold_forces",
            "model_xml",
            "physical_params",
            "to_xml",
            "visual_meshes",
        ),
        "rps3_mj.mj.loader": ("load", "params_from_model"),
        "rps3_mj.mj.state": ("set_state",),
    },
    "rps3_mj.scenarios": {"rps3_mj.studies.scenarios": ("SCENARIO_NAMES", "get", "names")},
    "rps3_mj.results": {"rps3_mj.sim.results": ("CSV_COLUMNS",)},
    "rps3_mj.task_dynamics": {"rps3_mj.model.task_dynamics": ("TaskModel",)},
    "rps3_mj.reproduction": {"rps3_mj.studies.paper": _PAPER},
}


def export(old: str, namespace: dict[str, Any]) -> list[str]:
    """Bind the names :data:`OLD_SPELLINGS` lists for module ``old`` into ``namespace`` (that
    module's globals) and return them, sorted, for its ``__all__``."""
    names = []
    for home, listed in OLD_SPELLINGS[old].items():
        module = importlib.import_module(home)
        for name in listed:
            namespace[name] = getattr(module, name)
            names.append(name)
    return sorted(names)
