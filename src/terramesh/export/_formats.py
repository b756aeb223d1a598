"""The formats terramesh writes itself (a leaf module: the package and its format modules
both need the table, and a format module never imports its package)."""

#: Suffix -> module of this package; anything else goes through :mod:`.meshio_io`.
FORMATS = {".vtu": "vtu", ".msh": "msh", ".inp": "inp", ".xdmf": "xdmf", ".exo": "exodus", ".e": "exodus", ".pvtu": "pvtu"}
