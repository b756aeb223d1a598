"""The version, single-sourced here: pyproject.toml reads it (``[tool.setuptools.dynamic]``), so
the CLI's start does not import ``importlib.metadata`` (~30 ms) to learn it."""

__version__ = "0.1.0"
