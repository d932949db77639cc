# The same checks as CI's first two steps (`pre-commit install` once; they then run before each commit).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (make lint)
        entry: make lint
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy (make type)
        entry: make type
        language: system
        pass_filenames: false
        types: [python]
