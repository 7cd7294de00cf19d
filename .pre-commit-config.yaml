# Formatters and linters, run before each commit (pre-commit install) and by `make lint`.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: clang-format
        name: clang-format
        entry: clang-format --dry-run --Werror
        language: system
        types_or: [c++]
      - id: mypy
        name: mypy
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: import-linter
        name: import-linter (the package's layers, pyproject.toml [tool.importlinter])
        entry: bash -c 'cd python && ../.venv/bin/lint-imports ../pyproject.toml --no-cache'
        language: system
        pass_filenames: false
        types: [python]
