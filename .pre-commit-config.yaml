# The checks CI runs before the tests (.ci/run), for contributors who want them at commit time:
#   pip install -e ".[lint,dask]" pre-commit && pre-commit install
# Local hooks: they run the ruff and mypy of the `lint` extra (pinned in pyproject.toml, the
# versions CI uses) from the active environment, so no hook repository is fetched; mypy needs
# the package's dependencies installed there (their types are part of the check). Settings for
# all three live in pyproject.toml ([tool.ruff], [tool.mypy]).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check
        language: system
        types: [python]
        files: ^(rps3_mj|tests|validate)/
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check
        language: system
        types: [python]
        files: ^(rps3_mj|tests|validate)/
      - id: mypy
        name: mypy (the package, config in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        types_or: [python, toml]
        files: ^(rps3_mj/|pyproject\.toml$)
