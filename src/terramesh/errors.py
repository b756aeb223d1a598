"""One exception root for terramesh.

Every error raised on purpose by terramesh derives from :class:`TerrameshError`, and each
subclass also inherits the stdlib category it belongs to, so callers that catch ``ValueError``
or ``ImportError`` keep working. Only :mod:`terramesh.cli` maps them to exit codes.
"""

from __future__ import annotations


class TerrameshError(Exception):
    """Root of every error terramesh raises on purpose."""


class InputError(TerrameshError, ValueError):
    """Bad input: a file, a parameter or a combination that cannot be honoured (exit 2)."""


class OutputExistsError(InputError, FileExistsError):
    """An output file exists and ``overwrite`` was not asked for (exit 2)."""


class MeshingError(TerrameshError, RuntimeError):
    """A stage could not build a valid result from valid-looking input."""


class ValidationError(TerrameshError, RuntimeError):
    """A mesh failed its validation report (exit 1)."""

    def __init__(self, message: str, report=None):
        super().__init__(message)
        self.report = report


class MissingDependencyError(TerrameshError, ImportError):
    """An optional dependency is needed; the message names the extra to install."""


def require(module: str, extra: str | None = None):
    """Import a lazily loaded dependency or fail saying how to install it.

    Parameters
    ----------
    module : str
        Importable module name, e.g. ``"gmsh"``.
    extra : str, optional
        The terramesh extra that installs it (``"gmsh"``); None for a core dependency that
        a broken environment lacks.
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        if extra is None:
            how = f"it is a dependency of terramesh: reinstall it with: pip install {module}"
        else:
            how = f"it is optional: install it with: pip install 'terramesh[{extra}]'"
        raise MissingDependencyError(f"this needs '{module}', which is not installed (found: {exc}); {how}") from exc
