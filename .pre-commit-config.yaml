# pre-commit install   (once; then on every commit). Every hook is local, its tool installed
# from PyPI by pre-commit itself, so no hook repository has to be cloned.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff (lint, imports, docstrings)
        entry: ruff check --fix
        language: python
        additional_dependencies: ["ruff==0.17.8"]
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff (format)
        entry: ruff format
        language: python
        additional_dependencies: ["ruff==0.17.8"]
        types_or: [python, pyi]
      - id: test-fast
        name: the fast tests (make test-fast)
        entry: make test-fast
        language: system
        pass_filenames: false
        types: [python]
        stages: [pre-push]
