"""Numbers as the ``rps3`` commands print them: 3 significant figures in the unit the text
names, so that a 2.32e-04 mrad error never reads ``0.00`` (the summary table of ``rps3
simulate``, the line of ``rps3 view``)."""

from __future__ import annotations

import math

__all__ = ["sig"]


def sig(v: float, width: int = 0) -> str:
    """``v`` with 3 significant figures (``0.390``, ``537``, ``2.32e-04``; scientific notation
    when small or large), right-aligned in ``width`` characters; ``0`` for zero, ``never``
    for +inf (a time never reached), ``n/a`` for NaN and -inf."""
    v = float(v)
    if not math.isfinite(v):
        text = "never" if v > 0 else "n/a"
    elif v == 0.0:
        text = "0"
    else:
        text = f"{v:#.3g}"  # '#' keeps significant trailing zeros (0.390); drop a bare point
        text = text.rstrip(".") if text.endswith(".") else text
    return f"{text:>{width}}"
