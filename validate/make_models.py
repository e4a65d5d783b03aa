"""Regenerate the generated files of models/: the mechanism files and the visual meshes.

Usage: python validate/make_models.py [--out models]

``models/rps3.xml`` (physical legs) and ``models/rps3_massless.xml`` (the paper's massless legs)
are ``rps3_mj.mjmodel.model_xml(name)`` verbatim, ``models/assets/*.stl`` are
``rps3_mj.mjmodel.visual_meshes()`` (tests check all of them are current). Deterministic: the
same code gives the same bytes. ``models/scene.xml`` and ``models/scene_massless.xml`` are
written by hand and include them. Each file is written to a temporary name in the same folder
and then renamed.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from rps3_mj import mjmodel


def _write(path: Path, blob: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=mjmodel.MODEL_DIR,
                        help="model folder to write the mechanism files and assets/ into "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    assets = args.out / "assets"
    assets.mkdir(parents=True, exist_ok=True)
    for name, blob in mjmodel.visual_meshes().items():
        _write(assets / name, blob)
        print(f"wrote {assets / name} ({len(blob)} bytes)")
    for name in mjmodel.MODEL_FILES:
        xml = mjmodel.model_xml(name)
        _write(args.out / name, xml.encode())
        print(f"wrote {args.out / name} ({len(xml)} chars)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
