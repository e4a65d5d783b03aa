"""Regenerate models/rps3.xml and the visual meshes models/assets/*.stl from rps3_mj.mjmodel.

Usage: python validate/make_models.py [--out models]

``models/rps3.xml`` is ``rps3_mj.mjmodel.to_xml(Params())`` verbatim (a test checks it);
``models/scene.xml`` is written by hand and includes it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rps3_mj import Params, mjmodel


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=mjmodel.MODEL_DIR,
                        help="model folder to write rps3.xml and assets/ into (default: %(default)s)")
    args = parser.parse_args(argv)
    assets = args.out / "assets"
    assets.mkdir(parents=True, exist_ok=True)
    for name, blob in mjmodel.visual_meshes().items():
        (assets / name).write_bytes(blob)
        print(f"wrote {assets / name} ({len(blob)} bytes)")
    xml = mjmodel.to_xml(Params())
    (args.out / "rps3.xml").write_text(xml)
    print(f"wrote {args.out / 'rps3.xml'} ({len(xml)} chars)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
