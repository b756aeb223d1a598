# The same checks as .ci/run's lint step (make lint), with the project's own ruff:
#   pip install pre-commit && pre-commit install
# Local hooks (language: system) need no network: they run the ruff in the active venv.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check
        language: system
        types: [python]
