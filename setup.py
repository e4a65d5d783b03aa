"""Package layout that pyproject.toml cannot express: the top-level ``models/`` folder (the
single source of truth for the MJCF and its assets) ships inside the package as
``rps3_mj/models`` (package data, see ``[tool.setuptools.package-data]``), so that an installed
wheel finds its models from any folder (``rps3_mj.mj.loader.MODEL_DIR``). Everything else is in
pyproject.toml."""

from setuptools import find_packages, setup

setup(packages=find_packages(include=["rps3_mj", "rps3_mj.*"]) + ["rps3_mj.models"],
      package_dir={"rps3_mj.models": "models"})
