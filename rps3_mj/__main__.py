"""``python -m rps3_mj ...``: the ``rps3`` command (:func:`rps3_mj.cli.main`), for an
environment whose scripts folder is not on ``PATH``."""

from __future__ import annotations

import sys

__all__: list[str] = []

if __name__ == "__main__":
    from rps3_mj.cli import main

    sys.exit(main())
