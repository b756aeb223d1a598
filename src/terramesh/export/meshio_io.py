"""Every other format, through meshio: tets and tagged triangles, tags as cell data.

Names of tags and the CRS are stored by none of these formats; the integer ids are those of
DESIGN.md (1 top, 2 bottom, 3 west, 4 east, 5 south, 6 north). What each keeps beyond the
points and tets is :data:`KEEPS` (a round-trip test holds every format to it); writing one that
drops the materials or the tags says so in a warning.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from terramesh.errors import InputError
from terramesh.export._atomic import atomic, transaction
from terramesh.export._meta import from_meshio
from terramesh.records import TetMesh

log = logging.getLogger(__name__)

#: The meshio formats that hold this mesh — tets, tagged triangles — and read back to it
#: (each tried: .stl, .ply, .obj, .off keep only triangles; .bdf, .su2, .f3grid writers fail
#: on it; .ugrid, .h5m, .avs, .hmf, .tec do not read back). Exodus is terramesh's own
#: (:mod:`.exodus`).
ROUND_TRIP = (
    ".vtk",
    ".xmf",
    ".med",
    ".mesh",
    ".meshb",
    ".cgns",
    ".mdpa",
    ".vol",
    ".post",
    ".post.gz",
    ".dato",
    ".dato.gz",
)
#: What each format keeps of the materials and the face tags (tests/test_export.py checks every
#: one by writing and reading back; Medit's one reference per element carries the material on
#: tets and the tag on triangles). (DOLFIN .xml and TetGen .node/.ele were dropped: they keep
#: tets only and came back as several files, one of them not read back.)
KEEPS = {".vtk": {"materials", "tags"}, ".xmf": {"materials", "tags"}, ".med": {"materials", "tags"}}
KEEPS |= {".mesh": {"materials", "tags"}, ".meshb": {"materials", "tags"}}


def supported() -> str:
    """The output suffixes terramesh writes, as a message lists them."""
    from terramesh.export._formats import FORMATS

    return " ".join(tuple(FORMATS) + ROUND_TRIP)


def meshio_format(path: Path) -> str:
    """meshio's format name for a file suffix, or a clear error naming the supported suffixes
    (before any work: the caller checks outputs first)."""
    import meshio

    ext = "".join(path.suffixes[-2:]) if len(path.suffixes) > 1 else path.suffix
    for candidate in (ext.lower(), path.suffix.lower()):
        if candidate in ROUND_TRIP:
            return meshio.extension_to_filetypes[candidate][0]
    raise InputError(f"expected an output suffix terramesh writes ({supported()}), found '{path.suffix or path.name}'")


@contextlib.contextmanager
def _chatter_to_log():
    """meshio prints its warnings to stderr itself (with rich); they go to our log instead, as
    one warning each, so that -q silences them and nothing reaches a user unprefixed."""
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            yield
    finally:
        _log_chatter(buf.getvalue())


def _log_chatter(said: str) -> None:
    for part in said.split("Warning:"):
        text = " ".join(part.split())
        if text:
            log.warning("meshio: %s", text)


def keeps(path: Path) -> set:
    """What the format of ``path`` keeps of the materials and tags ({"materials", "tags"} or less)."""
    ext = "".join(Path(path).suffixes[-2:]).lower() if len(Path(path).suffixes) > 1 else Path(path).suffix.lower()
    return KEEPS.get(ext, KEEPS.get(Path(path).suffix.lower(), set()))


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False) -> list[Path]:
    """Write through meshio. meshio is given a file in a temporary folder beside ``path``, and
    every file it makes there (an ``.xmf``'s ``.h5``) is placed together (all or none)."""
    import meshio

    path = Path(path)
    fmt = meshio_format(path)
    if fmt == "medit":  # (one reference per element: the material of a tet, the tag of a face)
        cell_data = {"medit:ref": [mesh.materials, mesh.face_tags]}
    else:
        cell_data = {
            "material": [mesh.materials, np.zeros(len(mesh.boundary_faces), np.int32)],
            "boundary_tag": [np.zeros(len(mesh.tets), np.int32), mesh.face_tags],
        }
    m = meshio.Mesh(
        np.asarray(mesh.points), [("tetra", np.asarray(mesh.tets)), ("triangle", np.asarray(mesh.boundary_faces))], cell_data=cell_data
    )
    lost = {"materials", "tags"} - keeps(path)
    if lost:
        log.warning(
            "%s keeps the points and tets but not the %s: write .vtu, .msh, .exo, .inp or .xdmf to keep them",
            path.name,
            " or the ".join(sorted(lost)),
        )
    with tempfile.TemporaryDirectory(prefix=f".{path.stem}.", suffix=".tmp", dir=path.resolve().parent) as folder:
        try:
            with _chatter_to_log():
                meshio.write(Path(folder) / path.name, m, file_format=fmt)
        except (ImportError, AssertionError, ValueError, KeyError, TypeError, NotImplementedError) as exc:
            # meshio's writers refuse what they cannot hold in assorted ways: one line, exit 2
            raise InputError(
                f"expected a format meshio can write tetrahedra and tagged triangles to, found its '{fmt}' writer refusing "
                f"this mesh ({type(exc).__name__}: {str(exc)[:120] or 'no message'}); use .vtu, .msh, .inp or .xdmf"
            ) from None
        made = sorted(Path(folder).iterdir(), key=lambda p: p.name != path.name)
        with transaction():
            for f in made:
                with atomic(path.parent / f.name, overwrite) as tmp:
                    os.replace(f, tmp)
    return [path.parent / f.name for f in made]


def read(path: Path) -> TetMesh:
    import meshio

    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            m = meshio.read(path)
    except (Exception, SystemExit) as exc:  # meshio exits on some read errors, having said why
        said = " ".join(buf.getvalue().replace("Error:", " ").split())
        why = said or ("meshio gave up" if isinstance(exc, SystemExit) else f"{type(exc).__name__}: {str(exc)[:120] or 'no message'}")
        raise InputError(f"expected a mesh file meshio can read at '{path}', found one it cannot ({why}): truncated or corrupt?") from None
    _log_chatter(buf.getvalue())
    tag_key = next((k for k in ("boundary_tag", "gmsh:physical", "medit:ref", "cell_tags") if k in m.cell_data), None)
    mat_key = next((k for k in ("material", "MaterialIDs", "gmsh:physical", "medit:ref") if k in m.cell_data), None)
    mesh = from_meshio(m, path, tag_key, mat_key)
    if not len(mesh.boundary_faces) and "MaterialIDs" in m.cell_data:
        mesh = _with_ogs_boundaries(mesh, Path(path))
    return mesh


def _with_ogs_boundaries(mesh: TetMesh, path: Path) -> TetMesh:
    """An OpenGeoSys bulk mesh with the faces of its boundary meshes beside it —
    ``<stem>_<tag>.vtu`` triangles whose ``bulk_node_ids`` point into it (``export --ogs``,
    OGS's own tools) — each tagged by the name after the stem; the mesh as it is when there
    are none. (Each face is its bulk element's own, OGS's local face: outward.)"""
    import glob

    import meshio

    from terramesh.names import TAG_IDS

    faces, tags, names = [], [], {}
    for part in sorted(path.parent.glob(glob.escape(path.stem) + "_*.vtu")):
        with contextlib.redirect_stderr(io.StringIO()):
            try:
                b = meshio.read(part)
            except (Exception, SystemExit):
                continue  # (not a boundary mesh this reader knows: left out, as any other file)
        tri, ids = b.cells_dict.get("triangle"), b.point_data.get("bulk_node_ids")
        if tri is None or ids is None or not len(tri):
            continue
        ids = np.asarray(ids, dtype=np.int64).ravel()
        if ids.min() < 0 or ids.max() >= mesh.n_points:
            continue
        name = part.stem[len(path.stem) + 1 :]
        tid = TAG_IDS.get(name, max([*TAG_IDS.values(), *names]) + 1)
        faces.append(ids[np.asarray(tri)])
        tags.append(np.full(len(tri), tid, np.int32))
        names[tid] = name
    if not faces:
        return mesh
    from dataclasses import replace

    log.info("%s: the faces of %d OpenGeoSys boundary meshes beside it read (%s)", path.name, len(names), ", ".join(names.values()))
    return replace(mesh, boundary_faces=np.concatenate(faces), face_tags=np.concatenate(tags), tag_names=names)
