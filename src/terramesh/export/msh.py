"""Gmsh MSH 4.1, binary, written by hand (gmsh itself is GPL and stays optional).

One volume entity and physical group per material (dim 3, tag = material id, named),
one surface entity and physical group per boundary tag (dim 2, tag = tag id, named ``top``,
``bottom``, ...), and one curve entity and physical group per fault with tip edges (dim 1,
tag = the fault's tag id, named ``fault_<name>_edges``: where it ends inside the block,
:func:`terramesh.check.topology.fault_tip_edges`). Node tags are 1-based ids; tets are
element type 4, triangles type 2, tip edges type 1 and their vertices type 15 (a dim-0 group of
the same name: PETSc 3.18 reads point elements as "Vertex Sets", not line elements).
Provenance goes in a ``$Terramesh`` section (one JSON line) after ``$Elements``, which gmsh,
meshio and PETSc's DMPlex reader skip as an unknown section, as the format allows (PETSc wants
``$Entities`` right after ``$PhysicalNames``).
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from terramesh.errors import InputError
from terramesh.export._atomic import atomic
from terramesh.export._meta import distinct_ids, from_meshio, meta_json
from terramesh.records import TetMesh

_CHUNK = 1 << 20
GMSH_TET, GMSH_TRI, GMSH_LINE, GMSH_POINT = 4, 2, 1, 15


def _i(*v):
    return np.array(v, dtype="<i4").tobytes()


def _u(*v):
    return np.array(v, dtype="<u8").tobytes()


def _d(*v):
    return np.array(v, dtype="<f8").tobytes()


def _element_block(f, dim, tag, etype, conn, first_tag):
    """Write one element block: header, then rows (tag, node tags...) as uint64, chunked."""
    n = len(conn)
    f.write(_i(dim, tag, etype) + _u(n))
    k = conn.shape[1]
    for lo in range(0, n, _CHUNK):
        c = conn[lo : lo + _CHUNK]
        rows = np.empty((len(c), k + 1), dtype="<u8")
        rows[:, 0] = np.arange(first_tag + lo, first_tag + lo + len(c), dtype=np.uint64)
        rows[:, 1:] = c
        rows[:, 1:] += 1
        f.write(memoryview(rows).cast("B"))


#: Bytes read from the end of a file for the ``$Terramesh`` section (one JSON line).
_TAIL = 1 << 22


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False) -> list[Path]:
    """Write binary MSH 4.1 with named physical groups."""
    from terramesh.check.topology import fault_tip_edges

    P, T, F = mesh.points, mesh.tets, mesh.boundary_faces
    tips = fault_tip_edges(mesh)
    mats = distinct_ids(mesh.materials)
    tags = np.unique(mesh.face_tags).tolist()
    lo, hi = P.min(axis=0), P.max(axis=0)
    box = _d(*lo, *hi)
    with atomic(path, overwrite) as tmp, open(tmp, "wb") as f:
        f.write(b"$MeshFormat\n4.1 1 8\n" + _i(1) + b"\n$EndMeshFormat\n")
        names = [(3, m, mesh.material_names.get(m, f"material_{m}")) for m in mats]
        names += [(2, t, mesh.tag_names.get(t, f"tag_{t}")) for t in tags]
        names += [(1, t, f"{mesh.tag_names[t]}_edges") for t in tips]
        # The tip edges' vertices too (dim 0): PETSc 3.18's DMPlex reader makes "Vertex Sets"
        # of point elements but skips line elements in a 3D mesh.
        tip_nodes = {t: np.unique(e) for t, e in tips.items()}
        names += [(0, t, f"{mesh.tag_names[t]}_edges") for t in tips]
        f.write(b"$PhysicalNames\n" + f"{len(names)}\n".encode())
        for dim, tag, name in names:
            f.write(f'{dim} {tag} "{name}"\n'.encode("utf-8"))
        f.write(b"$EndPhysicalNames\n")
        f.write(b"$Entities\n" + _u(len(tips), len(tips), len(tags), len(mats)))
        for t, v in tip_nodes.items():
            f.write(_i(t) + _d(*P[v[0]]) + _u(1) + _i(t))
        for t in tips:
            f.write(_i(t) + box + _u(1) + _i(t) + _u(0))
        for t in tags:
            f.write(_i(t) + box + _u(1) + _i(t) + _u(0))
        for m in mats:
            f.write(_i(m) + box + _u(1) + _i(m) + _u(len(tags)) + _i(*tags))
        f.write(b"\n$EndEntities\n")
        n = len(P)
        f.write(b"$Nodes\n" + _u(1, n, 1, n) + _i(3, mats[0], 0) + _u(n))
        for lo_ in range(0, n, _CHUNK):
            f.write(np.arange(lo_ + 1, min(lo_ + _CHUNK, n) + 1, dtype="<u8").tobytes())
        for lo_ in range(0, n, _CHUNK):
            f.write(memoryview(np.ascontiguousarray(P[lo_ : lo_ + _CHUNK], dtype="<f8")).cast("B"))
        f.write(b"\n$EndNodes\n")
        n_el = len(T) + len(F) + sum(len(e) for e in tips.values()) + sum(len(v) for v in tip_nodes.values())
        f.write(b"$Elements\n" + _u(len(mats) + len(tags) + 2 * len(tips), n_el, 1, n_el))
        first = 1
        for m in mats:
            conn = T if len(mats) == 1 else T[mesh.materials == m]
            _element_block(f, 3, m, GMSH_TET, conn, first)
            first += len(conn)
        for t in tags:
            conn = F[mesh.face_tags == t]
            _element_block(f, 2, t, GMSH_TRI, conn, first)
            first += len(conn)
        for t, e in tips.items():
            _element_block(f, 1, t, GMSH_LINE, e, first)
            first += len(e)
        for t, v in tip_nodes.items():
            _element_block(f, 0, t, GMSH_POINT, v[:, None], first)
            first += len(v)
        f.write(b"\n$EndElements\n")
        # (after $Elements: PETSc's DMPlex reader, PyLith's, expects $Entities right after
        # $PhysicalNames; gmsh and meshio skip an unknown section wherever it is)
        f.write(b"$Terramesh\n" + meta_json(mesh).replace("\n", " ").encode("utf-8") + b"\n$EndTerramesh\n")
    return [path]


def read(path: Path) -> TetMesh:
    """Read a ``.msh`` (ours or any gmsh tet mesh) through meshio; names from physical groups."""
    import meshio

    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
        fh.seek(max(0, path.stat().st_size - _TAIL))
        tail = fh.read()
    if not head.startswith(b"$MeshFormat"):
        raise InputError(f"expected a Gmsh .msh file at '{path}', found {head[:20]!r}")
    # Our provenance: the last section (older files have it right after $MeshFormat)
    m_meta = re.search(rb"\$Terramesh\n(.*?)\n\$EndTerramesh\n?$", tail, re.S) or re.search(
        rb"\$Terramesh\n(.*?)\n\$EndTerramesh", head, re.S
    )
    try:
        m = meshio.read(path, file_format="gmsh")
    except (Exception, SystemExit) as exc:  # meshio raises assorted errors, and exits on some
        raise InputError(f"expected a readable .msh at '{path}', found a corrupt file ({exc})") from None
    mesh = from_meshio(m, path, "gmsh:physical", "gmsh:physical", m_meta.group(1).decode() if m_meta else None)
    if not m_meta:  # a foreign file: names from the physical groups
        tag_names = {int(v[0]): k for k, v in m.field_data.items() if int(v[1]) == 2}
        mat_names = {int(v[0]): k for k, v in m.field_data.items() if int(v[1]) == 3}
        mesh = replace(mesh, tag_names=tag_names or mesh.tag_names, material_names=mat_names or mesh.material_names)
    return mesh


def pylith_cfg(mesh: TetMesh, msh: Path) -> str:
    """A PyLith 3 ``.cfg`` fragment for ``msh`` (this mesh written as ``.msh``): the reader with
    the PETSc options that give a label per physical group name (and mark their vertices), and
    every material, boundary and fault group of this mesh by label name and value; the fault's
    buried edges as its ``edge`` vertex group. The physics (properties, boundary values, fault
    slip) is the user's to add: the groups are what terramesh knows."""
    from terramesh.check.topology import fault_tip_edges
    from terramesh.records import FAULT_TAG_BASE

    tips = fault_tip_edges(mesh)
    mats = [int(m) for m in np.unique(mesh.materials)]
    tags = [int(t) for t in np.unique(mesh.face_tags)]
    names = mesh.tag_names
    mname = {m: mesh.material_names.get(m, f"material_{m}") for m in mats}
    bcs = [t for t in tags if t < FAULT_TAG_BASE and not names.get(t, "").startswith("horizon_")]
    faults = [t for t in tags if t >= FAULT_TAG_BASE]
    out = [
        f"# PyLith 3 groups of {msh.name}, written by terramesh {mesh.meta.get('terramesh_version', '')}.",
        "# Materials, boundaries and faults by label name and value; add their physics.",
        "[pylithapp.mesh_generator]",
        "reader = pylith.meshio.MeshIOPetsc",
        f"reader.filename = {msh.name}",
        "reader.coordsys.space_dim = 3",
        "",
        "[pylithapp.petsc]",
        "# one label per physical group name, and the vertices of labelled elements marked",
        "dm_plex_gmsh_use_regions = true",
        "dm_plex_gmsh_mark_vertices = true",
        "",
        "[pylithapp.problem]",
        f"materials = [{', '.join(mname[m] for m in mats)}]",
        f"bc = [{', '.join(names.get(t, f'tag_{t}') for t in bcs)}]",
    ]
    if faults:
        out.append(f"interfaces = [{', '.join(names[t] for t in faults)}]")
    for m in mats:
        out += ["", f"[pylithapp.problem.materials.{mname[m]}]", f"label = {mname[m]}", f"label_value = {m}"]
    for t in bcs:
        n = names.get(t, f"tag_{t}")
        out += ["", f"[pylithapp.problem.bc.{n}]", f"label = {n}", f"label_value = {t}"]
    for t in faults:
        out += ["", f"[pylithapp.problem.interfaces.{names[t]}]", f"label = {names[t]}", f"label_value = {t}"]
        if t in tips:  # a fault that ends inside the block: its buried edges stay unsplit
            out += [f"edge = {names[t]}_edges", f"edge_value = {t}"]
    return "\n".join(out) + "\n"
