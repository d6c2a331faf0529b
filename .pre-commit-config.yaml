# `pre-commit install` (after `make setup`) runs these on every commit: the same ruff (lint and
# format) and mypy as `make lint`, from .venv, with pyproject.toml's settings; no download (repo: local).
# `pre-commit run --all-files` runs them over the whole tree.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy
        # pyproject.toml's files, not the staged ones alone: a change in one module can
        # break the types of another that imports it
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types_or: [python, pyi]
