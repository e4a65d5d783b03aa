"""Argument types shared by the ``rps3`` subcommands: each turns a bad value into argparse's
one-line usage error (exit status 2) that names the option and what it expected."""

from __future__ import annotations

import argparse
import difflib
import math
from collections.abc import Callable
from typing import Any, NoReturn

__all__ = [
    "OneLineParser",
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
