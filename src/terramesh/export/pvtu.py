"""Partitioned output for MPI solvers: ``OUT.pvtu``, its pieces ``OUT/OUT_<k>.vtu`` and
the tagged faces ``OUT/OUT_faces.vtu``.

The tets are split into ``partitions`` parts by METIS (pymetis, on the dual graph of shared
faces; balanced within METIS' 3 % default imbalance). Each piece is a volume ``.vtu`` of its
tets (as :mod:`.vtu` writes them: ``material``, ``material_name``, the names) with
``GlobalNodeId`` (Int64, point data), ``GlobalCellId`` (Int64, cell data) and ``vtkGhostType``
(UInt8, point data: 1 = a duplicate of a node owned by a lower-numbered piece — the interface
nodes — as VTK marks duplicate points). The faces file is the whole mesh's tagged faces in
global node numbers (``bulk_node_ids``) with ``partition``, the piece of the tet each face
belongs to. The ``.pvtu`` lists the pieces; ParaView and VTK's
``vtkXMLPUnstructuredGridReader`` read it. Reading it back (:func:`read`) assembles the whole
mesh from the global ids and checks that the pieces' union is it: every tet once, shared
nodes at one place, the faces on those nodes.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from terramesh.errors import InputError
from terramesh.export._atomic import atomic, atomic_dir
from terramesh.export._partition import given_parts, part_cells, partition
from terramesh.records import TetMesh

#: Peak memory of :func:`read_partitioned` (bytes a tet, the interpreter's included): every
#: piece's arrays and the assembled int64 mesh at once — 112 measured for the 2 x 2 tiles of
#: the graded 513² bench block (10 M tets), 118 for the whole driver of that tiled run with its
#: ``.msh`` gathered (Dask's client included).
READ_BYTES_PER_TET = 125


def pieces_folder(path: Path) -> Path:
    return Path(path).with_suffix("")


def faces_name(folder: Path) -> str:
    """The faces file's name in the pieces' folder."""
    return f"{Path(folder).name}_faces.vtu"


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False, partitions: int | np.ndarray | None = None) -> list[Path]:
    """Write ``path`` (.pvtu) and its pieces (a folder beside it, all or nothing): METIS'
    ``partitions`` parts, or the part of each tet given as an array (n_tets,)."""
    import contextvars
    from concurrent.futures import ThreadPoolExecutor
    from dataclasses import replace

    from terramesh.check.topology import face_owners, marked
    from terramesh.export import vtu

    if partitions is None:
        raise InputError(f"expected --partitions N with a .pvtu output, found none for '{path.name}'")
    given = np.ndim(partitions) == 1  # (the part of each tet, e.g. a tiled run's pieces)
    fixed = given_parts(partitions, mesh.n_tets) if given else None
    n = int(fixed.max(initial=0)) + 1 if given else int(partitions)
    folder = pieces_folder(path)
    names = [f"{folder.name}_{k}.vtu" for k in range(n)]
    empty = np.zeros((0, 3), np.int64)
    T = mesh.tets

    def piece(tmp_dir, k, cells, nodes, ghost):
        lookup = np.empty(mesh.n_points, np.int32 if len(nodes) < 1 << 31 else np.int64)  # (a piece's own: pieces run on two threads)
        lookup[nodes] = np.arange(len(nodes))
        part = replace(
            mesh,
            points=np.take(mesh.points, nodes, axis=0),  # (take: 4-7x a fancy index of rows)
            tets=lookup[np.take(T, cells, axis=0)],
            materials=mesh.materials[cells],
            boundary_faces=empty,
            face_tags=np.zeros(0, np.int32),
        )
        point_data = {"GlobalNodeId": nodes.astype(np.int64), "vtkGhostType": ghost}
        vtu.write(part, tmp_dir / names[k], point_data=point_data, cell_data={"GlobalCellId": cells.astype(np.int64)}, faces=False)

    def run(pool, fn, *args, **kwargs):  # (in a copy of this context: the writes join this transaction)
        return pool.submit(contextvars.copy_context().run, fn, *args, **kwargs)

    # Two threads (NumPy's gathers and the file writes run without the GIL): the faces'
    # owners beside METIS; then each piece's nodes; then the pieces, each with its own lookup.
    with ThreadPoolExecutor(2) as pool, atomic_dir(folder, overwrite) as tmp_dir:
        owners = run(pool, face_owners, T, mesh.boundary_faces)
        parts = fixed if given else partition(mesh, n)
        cells_of = part_cells(parts, n)
        nodes_of = list(pool.map(lambda c: marked(np.take(T, c, axis=0), mesh.n_points), cells_of))  # (each ascending)
        lowest = np.empty(mesh.n_points, np.int64)  # (the lowest piece holding each node)
        for k in range(n - 1, -1, -1):
            lowest[nodes_of[k]] = k
        # (a node a lower piece holds is its duplicate here: the ghost flag VTK's readers use)
        jobs = [run(pool, piece, tmp_dir, k, cells_of[k], nodes_of[k], (lowest[nodes_of[k]] < k).astype(np.uint8)) for k in range(n)]
        owner, _ = owners.result()
        faces_data = {"partition": parts[owner].astype(np.int32)}
        jobs.append(run(pool, vtu.write_faces, mesh, tmp_dir / faces_name(folder), face_data=faces_data, volume=path.name))
        for j in jobs:
            j.result()
        with atomic(path, overwrite) as tmp:
            tmp.write_text(pvtu_xml(folder.name, names), encoding="utf-8")
    return [path, folder]


def pvtu_xml(folder: str, names: list[str]) -> str:
    pieces = "".join(f"    <Piece Source={quoteattr(f'{folder}/{n}')}/>\n" for n in names)
    return (
        '<?xml version="1.0"?>\n<VTKFile type="PUnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
        '  <PUnstructuredGrid GhostLevel="0">\n'
        '    <PPointData><PDataArray type="Int64" Name="GlobalNodeId"/><PDataArray type="UInt8" Name="vtkGhostType"/></PPointData>\n'
        '    <PCellData Scalars="material"><PDataArray type="Int32" Name="material"/><PDataArray type="String" Name="material_name"/>'
        '<PDataArray type="Int64" Name="GlobalCellId"/></PCellData>\n'
        '    <PPoints><PDataArray type="Float64" NumberOfComponents="3"/></PPoints>\n'
        f"{pieces}  </PUnstructuredGrid>\n</VTKFile>\n"
    )


def read(path: Path) -> TetMesh:
    """The whole mesh of a ``.pvtu`` (see :func:`read_partitioned`)."""
    return read_partitioned(path)[0]


def _check_read_memory(path: Path, pieces: list) -> None:
    """Refuse, before reading, a partitioned mesh this machine cannot assemble: its tets
    counted from each piece's header (``NumberOfCells``, in the file's first bytes)."""
    import re

    from terramesh.resources import short_of

    tets = 0
    for p in pieces:
        if p.is_file():  # (a missing piece is said by the reading, naming it)
            with open(p, "rb") as f:
                m = re.search(rb'NumberOfCells="(\d+)"', f.read(1 << 16))
            tets += int(m.group(1)) if m else 0
    need = READ_BYTES_PER_TET * tets
    avail = short_of(need)
    if avail is not None:
        raise InputError(
            f"expected a partitioned mesh this machine can assemble, found '{Path(path).name}' of {tets:,} tets needing about "
            f"{need / 1e9:.1f} GB with {avail / 1e9:.1f} GB available; read its pieces one by one (e.g. ParaView) or free memory"
        )


def read_partitioned(path: Path):
    """(TetMesh, piece of each tet): the whole mesh assembled from a ``.pvtu`` and its pieces,
    checked to be one mesh: every global tet exactly once, every shared node at one place,
    the faces on those nodes."""
    import re
    from dataclasses import replace

    from terramesh.export import vtu

    text = Path(path).read_text(encoding="utf-8", errors="replace")
    sources = re.findall(r'<Piece\s+Source="([^"]+)"', text)
    if not sources:
        raise InputError(f"expected <Piece Source=...> entries in '{path}', found none")
    _check_read_memory(path, [Path(path).parent / s for s in sources])
    parts, first = [], None
    for s in sources:
        p = Path(path).parent / s
        if not p.is_file():
            raise InputError(f"expected the piece '{s}' of '{path}', found nothing at '{p}'")
        piece, points, cells = vtu.read_with_fields(p)  # (each piece read and parsed once)
        if "GlobalNodeId" not in points or "GlobalCellId" not in cells:
            raise InputError(f"expected GlobalNodeId and GlobalCellId in the piece '{p}', found {sorted(points)} / {sorted(cells)}")
        first = piece if first is None else first
        # Copies of what the assembly needs: the piece's arrays are views of its file's bytes,
        # which would otherwise stay held until every piece is read.
        gn, gc = points["GlobalNodeId"].ravel().astype(np.int64), cells["GlobalCellId"].ravel().astype(np.int64)
        parts.append((np.array(piece.points), np.array(piece.tets), np.array(piece.materials), gn, gc))
        del piece, points, cells
    n_nodes = 1 + max(int(g.max()) for *_, g, _ in parts)
    n_tets = sum(len(c) for *_, c in parts)
    P = np.full((n_nodes, 3), np.nan)
    T = np.full((n_tets, 4), -1, np.int64)
    M = np.zeros(n_tets, np.int32)
    seen = np.zeros(n_tets, np.int64)
    piece_of = np.zeros(n_tets, np.int64)
    for k, (points, tets, materials, gn, gc) in enumerate(parts):
        shared = ~np.isnan(P[gn, 0])
        if np.any(np.abs(P[gn[shared]] - points[shared]) > 0):
            raise InputError(f"expected the pieces of '{path}' to agree on their shared nodes, found different coordinates")
        P[gn] = points
        cells = gc
        if len(cells) != len(tets) or cells.min(initial=0) < 0 or cells.max(initial=-1) >= n_tets:
            raise InputError(f"expected one global tet id below {n_tets:,} per tet in the pieces of '{path}', found others")
        np.add.at(seen, cells, 1)
        T[cells] = gn[tets]
        M[cells] = materials
        piece_of[cells] = k
        parts[k] = None  # (this piece's arrays go as it is placed)
    if np.any(seen != 1) or np.isnan(P).any():
        raise InputError(
            f"expected the pieces of '{path}' to hold every tet once and every node, found {int((seen == 0).sum())} tets missing, "
            f"{int((seen > 1).sum())} repeated, {int(np.isnan(P[:, 0]).sum())} nodes missing"
        )
    folder = Path(path).parent / Path(sources[0]).parent
    faces, tags = vtu.read_companion(Path(path), folder / faces_name(folder), P)
    return replace(first, points=P, tets=T, materials=M, boundary_faces=faces, face_tags=tags), piece_of
