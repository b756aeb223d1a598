"""Stage 7: write (and read back) meshes; one module per format, the format from the suffix.

=========  ==============================================================  ===========
suffix     format                                                          module
=========  ==============================================================  ===========
``.vtu``   VTK XML unstructured grid of the tets + ``_faces.vtu`` of the tags :mod:`.vtu`
``.msh``   Gmsh MSH 4.1 binary, named physical groups                      :mod:`.msh`
``.inp``   Abaqus / CalculiX input, NSET/ELSET per tag, SURFACE per tag    :mod:`.inp`
``.xdmf``  XDMF 3 + HDF5 (``.h5`` beside it), tets and tagged faces grids  :mod:`.xdmf`
``.exo``   Exodus II (netCDF4): blocks per material, side/node sets per tag :mod:`.exodus`
``.pvtu``  partitioned VTK (METIS parts with global ids; ``--partitions N``)  :mod:`.pvtu`
other      whatever meshio writes (tags as cell data)                      :mod:`.meshio_io`
=========  ==============================================================  ===========

Every write is atomic: the file is written under a temporary name in the target folder and
renamed when complete, so a failure or Ctrl-C never leaves a partial output, and an existing
file is only replaced with ``overwrite=True``.
"""

from __future__ import annotations

from importlib import import_module
from pathlib import Path

from terramesh.errors import InputError, OutputExistsError
from terramesh.export._atomic import atomic, atomic_dir, transaction
from terramesh.export._formats import FORMATS
from terramesh.records import TetMesh

#: Peak bytes per tet a writer allocates beyond the mesh it writes (tracemalloc on a 2.4 M-tet
#: graded mesh, bench/bench_core.py's DEM at 257², with about 40 % margin; bench/bench_writers.py
#: at 9.7 M tets for the partitioned ones): the .vtu writer streams the lattice arrays; .msh,
#: .xdmf build their blocks; .inp writes text a chunk at a time; meshio copies the mesh into
#: its own record first (its writers measured 13-46 B/tet); a partitioned .msh holds its
#: entities' index runs (~22 B/tet measured), .pvtu its pieces (~4 B/tet; METIS on spatial bins).
WRITE_BYTES_PER_TET = {".vtu": 4, ".msh": 48, ".inp": 48, ".xdmf": 80, ".exo": 80, ".e": 80, ".pvtu": 48}
MESHIO_BYTES_PER_TET = 100
__all__ = [
    "FORMATS",
    "PARTITIONED",
    "MESHIO_BYTES_PER_TET",
    "WRITE_BYTES_PER_TET",
    "atomic",
    "atomic_dir",
    "check_partitions",
    "check_writable",
    "check_write_memory",
    "outputs_for",
    "read_mesh",
    "read_partitions",
    "transaction",
    "write_bytes",
    "write_mesh",
    "write_pairs",
]


#: The formats that hold partitions (``--partitions N``): pieces, or gmsh's partitioned entities.
PARTITIONED = (".pvtu", ".msh")


def check_partitions(outputs, partitions) -> None:
    """Refuse ``--partitions`` without an output that holds them, and a ``.pvtu`` without it."""
    suffixes = {Path(o).suffix.lower() for o in outputs}
    if partitions is not None and not (isinstance(partitions, int) and not isinstance(partitions, bool) and partitions >= 1):
        raise InputError(f"expected --partitions N with N >= 1, found {partitions}")
    if ".pvtu" in suffixes and partitions is None:
        raise InputError("expected --partitions N with a .pvtu output (its pieces are the parts), found none")
    if partitions is not None and not suffixes & set(PARTITIONED):
        raise InputError(f"expected an OUT.pvtu or OUT.msh output with --partitions (they hold the parts), found {sorted(suffixes)}")


def outputs_for(path: str | Path) -> list[Path]:
    """Every file a write to ``path`` creates (``.vtu`` also makes ``_faces.vtu``, ``.xdmf``
    ``.h5``, ``.pvtu`` the folder of its pieces)."""
    path = Path(path)
    extra = {
        ".xdmf": [path.with_suffix(".h5")],
        ".xmf": [path.with_suffix(".h5")],
        ".pvtu": [path.with_suffix("")],
        ".vtu": [path.with_name(f"{path.stem}_faces.vtu")],
    }
    return [path, *extra.get(path.suffix.lower(), [])]


def check_writable(path: str | Path, overwrite: bool = False, *, companions: bool = True) -> None:
    """Fail early when an output exists (without ``overwrite``) or its folder is missing;
    with ``companions`` the files a terramesh writer makes beside it too (:func:`outputs_for`;
    False for a file another writer makes alone, e.g. OpenGeoSys' ``.vtu``)."""
    for p in outputs_for(path) if companions else [Path(path)]:
        if p.exists() and not overwrite:
            raise OutputExistsError(f"expected a new output file, found an existing '{p}'; pass --overwrite to replace it")
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise InputError(f"expected an existing output folder, found no folder '{parent}'")
    # Writable is what a temp file there says (permissions, read-only mounts, /sys ...), not a
    # guess from mode bits: one is created and removed before any work.
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=".terramesh-probe.", dir=parent)
    except OSError as exc:
        raise InputError(f"expected an output folder terramesh can write in, found '{parent}' not writable ({exc.strerror})") from exc
    import os

    os.close(fd)
    os.unlink(probe)
    if Path(path).suffix.lower() not in FORMATS:
        import_module("terramesh.export.meshio_io").meshio_format(Path(path))


def write_bytes(paths, n_tets: int, per_tet: int | None = None) -> int:
    """The most memory (bytes) writing ``n_tets`` tets to any of ``paths`` allocates beyond the
    mesh (the writes run one after another, so the largest one counts); ``per_tet`` instead of
    the table where the caller knows the writer (e.g. meshio for OGS's ``.vtu`` files)."""
    if per_tet is not None:
        return int(per_tet * n_tets) if len(paths) else 0
    each = [WRITE_BYTES_PER_TET.get(Path(p).suffix.lower(), MESHIO_BYTES_PER_TET) for p in paths]
    return int(max(each, default=0) * n_tets)


def check_write_memory(paths, n_tets: int, per_tet: int | None = None) -> None:
    """Refuse, before writing, outputs whose writers would not fit in the memory available."""
    from terramesh.resources import short_of

    need = write_bytes(paths, n_tets, per_tet)
    avail = short_of(need)
    if avail is not None:
        worst = max(paths, key=lambda p: WRITE_BYTES_PER_TET.get(Path(p).suffix.lower(), MESHIO_BYTES_PER_TET))
        raise InputError(
            f"expected outputs that can be written in the memory available, found '{worst}' needing about "
            f"{need / 1e9:.1f} GB for {n_tets:,} tets with {avail / 1e9:.1f} GB available; write .vtu (it streams) or coarsen"
        )


def write_mesh(mesh: TetMesh, path: str | Path, *, overwrite: bool = False, **options) -> list[Path]:
    """Write a mesh, choosing the format from the suffix.

    Parameters
    ----------
    mesh : TetMesh
    path : str or Path
    overwrite : bool
        Replace existing files.
    **options
        Format options, e.g. ``compression="zlib"`` for ``.vtu``.

    Returns
    -------
    list of Path
        The files written.
    """
    path = Path(path)
    check_writable(path, overwrite)
    kind = FORMATS.get(path.suffix.lower(), "meshio_io")
    module = import_module(f".{kind}", __name__)
    return module.write(mesh, path, overwrite=overwrite, **options)


def read_mesh(path: str | Path) -> TetMesh:
    """Read a mesh written by terramesh (or any tet mesh meshio reads) back into a TetMesh."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected a mesh file, found nothing at '{path}'")
    kind = FORMATS.get(path.suffix.lower(), "meshio_io")
    module = import_module(f".{kind}", __name__)
    return module.read(path)


def read_partitions(path: str | Path):
    """(TetMesh, the part of each tet (n_tets,) or None) of a mesh file: the parts of a
    ``.pvtu`` (its pieces) or of a partitioned ``.msh``; None for a whole mesh."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in PARTITIONED and path.is_file():
        return import_module(f".{FORMATS[suffix]}", __name__).read_partitioned(path)
    return read_mesh(path), None


def write_pairs(mesh: TetMesh, pairs, path: Path, *, overwrite: bool = False) -> Path:
    """The split node pairs as CSV: ``fault,node,copy,x,y,z`` (1-based node ids, as in
    ``.msh`` and ``.inp``; the coordinates, which both share, in the mesh CRS)."""
    names = mesh.tag_names
    with atomic(path, overwrite) as tmp, open(tmp, "w") as f:
        f.write("fault,node,copy,x,y,z\n")
        for t, a, b in pairs.tolist():
            x, y, z = mesh.points[a].tolist()
            f.write(f"{names.get(int(t), t)},{a + 1},{b + 1},{x!r},{y!r},{z!r}\n")
    return path
