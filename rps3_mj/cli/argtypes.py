"""Argument types shared by the ``rps3`` subcommands: each turns a bad value into argparse's
one-line usage error (exit status 2) that names the option and what it expected."""

from __future__ import annotations

import argparse
import difflib
import math
from collections.abc import Callable
from typing import Any, NoReturn

__all__ = [
    "CONTROLLER_GROUPS",
    "OneLineParser",
    "add_controller_argument",
    "add_max_memory_argument",
    "add_overwrite_argument",
    "add_progress_argument",
    "add_scenario_argument",
    "controller_list",
    "duration_seconds",
    "nonnegative_integer",
    "nonnegative_number",
    "positive_number",
    "scenario_name",
    "size_arg",
    "whole_number",
]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are ONE line on stderr (what was wrong and
    where to look), exit status 2: ``rps3 simulate: error: argument --fps: ... (rps3 simulate
    --help lists the options)``. argparse itself prints the usage block above the message.
    Subparsers made by :meth:`argparse.ArgumentParser.add_subparsers` are of the same class."""

    def error(self, message: str) -> NoReturn:
        """Print ``message`` on one line of stderr and exit with status 2."""
        text = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {text} ({self.prog} --help lists the options)\n")

    def _get_value(self, action: argparse.Action, arg_string: str) -> Any:
        """One rule for every option with a fixed set of word choices: case-insensitive
        (``--controller SMC`` is ``smc``, as ``--scenario Nominal`` is ``nominal``)."""
        value = super()._get_value(action, arg_string)
        choices = action.choices
        if isinstance(value, str) and choices is not None and value not in choices:
            match = [c for c in choices if isinstance(c, str) and c.lower() == value.lower()]
            if len(match) == 1:
                return match[0]
        return value


def positive_number(what: str, unit: str) -> Callable[[str], float]:
    """An argparse type for a finite number > 0; messages read ``{what} must be > 0 {unit}``."""
    return _number(what, unit, zero_ok=False)


def nonnegative_number(what: str, unit: str) -> Callable[[str], float]:
    """An argparse type for a finite number >= 0; messages read ``{what} must be >= 0 {unit}``
    (``--delay``, ``--pose-noise``: 0 is the ideal value, not a mistake)."""
    return _number(what, unit, zero_ok=True)


def _number(what: str, unit: str, *, zero_ok: bool) -> Callable[[str], float]:
    bound = ">=" if zero_ok else ">"

    def parse(value: str) -> float:
        try:
            v = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{what} must be a number ({unit}), got {value!r}"
            ) from None
        if not (math.isfinite(v) and (v > 0 or (zero_ok and v == 0))):
            raise argparse.ArgumentTypeError(f"{what} must be {bound} 0 {unit}, got {value!r}")
        return v

    return parse


def add_overwrite_argument(p: argparse.ArgumentParser) -> None:
    """``--overwrite`` (alias ``--force``): replace files that existed before this run."""
    p.add_argument(
        "--overwrite",
        "--force",
        action="store_true",
        dest="overwrite",
        help="replace output files that already exist (default: refuse, before anything runs)",
    )


def add_progress_argument(p: argparse.ArgumentParser, *, more: str = "") -> None:
    """``--progress`` / ``--no-progress`` (default ``None``: when stderr is a terminal);
    ``more`` ends the help text."""
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help=f"progress bar on stderr (default: when stderr is a terminal){more}",
    )


def add_max_memory_argument(p: argparse.ArgumentParser, *, help: str) -> None:
    """``--max-memory GB`` (default ``None``: :func:`rps3_mj.cli.session.memory_limit`'s)."""
    kind = positive_number("--max-memory", "GB")
    p.add_argument("--max-memory", type=kind, default=None, metavar="GB", help=help)


def nonnegative_integer(value: str) -> int:
    """An argparse type for a whole number >= 0 (e.g. ``--seed``)."""
    return _integer(value, 0)


#: ``--duration``: simulated time in seconds.
duration_seconds = positive_number("duration", "s")


def scenario_name(name: str) -> str:
    """The canonical name of a scenario of :mod:`rps3_mj.studies.scenarios`."""
    from rps3_mj.studies import scenarios

    try:
        return scenarios.get(name).name
    except ValueError as exc:
        close = difflib.get_close_matches(name.strip().lower(), scenarios.names(), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise argparse.ArgumentTypeError(f"{exc}{hint}") from None


def add_scenario_argument(p: argparse.ArgumentParser) -> None:
    """``--scenario NAME`` (default ``nominal``): a scenario of :mod:`rps3_mj.studies.scenarios`,
    as :func:`scenario_name` checks it."""
    from rps3_mj.studies import scenarios

    p.add_argument(
        "--scenario",
        type=scenario_name,
        default="nominal",
        help=f"one of {', '.join(scenarios.names())} (default: nominal)",
    )


def whole_number(value: str) -> int:
    """An argparse type for a whole number >= 1 (e.g. ``--max-frames``)."""
    return _integer(value, 1)


def _integer(value: str, least: int) -> int:
    try:
        v = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {value!r}") from None
    if v < least:
        raise argparse.ArgumentTypeError(f"must be >= {least}, got {value!r}")
    return v


def size_arg(value: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in pixels (:func:`rps3_mj.outputs.renderer.parse_size`): its message
    reaches the user (``--size 641x360``: "width and height must be positive and even ...")."""
    from rps3_mj.outputs.renderer import parse_size

    try:
        return parse_size(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: Names that stand for several controllers in ``--controller``: ``both`` keeps meaning the
#: paper's two; ``all`` is every controller a scenario builds
#: (:data:`rps3_mj.sim.scenario.CONTROLLER_NAMES`).
CONTROLLER_GROUPS = {"both": ("smc", "fl"), "all": None}


def controller_list(value: str) -> tuple[str, ...]:
    """``--controller``: a comma-separated list of controller names (case-insensitive, each
    once, in the order given), ``both`` (smc,fl) or ``all``; an unknown name is a one-line
    error that lists the known ones."""
    from rps3_mj.sim.scenario import CONTROLLER_NAMES

    out: list[str] = []
    for part in value.split(","):
        name = part.strip().lower()
        names: tuple[str, ...]
        if name in CONTROLLER_GROUPS:
            names = CONTROLLER_GROUPS[name] or CONTROLLER_NAMES
        elif name in CONTROLLER_NAMES:
            names = (name,)
        else:
            close = difflib.get_close_matches(name, CONTROLLER_NAMES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            known = ", ".join((*CONTROLLER_NAMES, *CONTROLLER_GROUPS))
            raise argparse.ArgumentTypeError(
                f"unknown controller {part.strip()!r}{hint}; known: {known} "
                f"(a comma-separated list, e.g. smc,fl,fli)"
            )
        out += [n for n in names if n not in out]
    return tuple(out)


def add_controller_argument(
    parser: argparse.ArgumentParser,
    *,
    default: str,
    most: int | None = None,
    what: str = "controller(s) to run",
) -> None:
    """The one declaration of ``--controller`` (``rps3 simulate``, ``rps3 view``): parsed by
    :func:`controller_list` into a tuple of names; ``most`` caps how many (``rps3 view`` runs
    one), a longer list is a one-line usage error."""
    from rps3_mj.sim.scenario import CONTROLLER_NAMES

    def parse(value: str) -> tuple[str, ...]:
        names = controller_list(value)
        if most is not None and len(names) > most:
            raise argparse.ArgumentTypeError(
                f"at most {most} controller{'s' if most > 1 else ''} here, got "
                f"{len(names)} ({','.join(names)})"
            )
        return names

    parse.__name__ = "controller list"  # argparse names the type in its messages
    parser.add_argument(
        "--controller",
        type=parse,
        default=parse(default),
        metavar="NAMES" if most != 1 else "NAME",
        help=f"{what}: {'a comma-separated list of ' if most != 1 else 'one of '}"
        f"{', '.join(CONTROLLER_NAMES)}"
        f"{'; both = smc,fl, all = every one' if most != 1 else ''} (default: {default})",
    )
