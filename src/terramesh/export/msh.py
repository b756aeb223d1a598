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

from terramesh.check.geometry import axis_bounds
from terramesh.errors import InputError
from terramesh.export._atomic import atomic
from terramesh.export._meta import distinct_ids, from_meshio, meta_json, parse_meta
from terramesh.export._partition import given_parts, node_parts, part_cells, partition
from terramesh.records import TetMesh

_CHUNK = 1 << 20
GMSH_TET, GMSH_TRI, GMSH_LINE, GMSH_POINT = 4, 2, 1, 15


def _i(*v):
    return np.array(v, dtype="<i4").tobytes()


def _u(*v):
    return np.array(v, dtype="<u8").tobytes()


def _d(*v):
    return np.array(v, dtype="<f8").tobytes()


def _element_block(f, dim, tag, etype, conn, elem_tags):
    """Write one element block: header, then rows (tag, node tags...) as uint64, chunked.
    ``elem_tags``: the elements' tags (n,), or the first of consecutive ones; ``conn``: the
    rows' nodes (n, k), or (tets, indices) to write ``tets[indices]`` (gathered a chunk at a
    time: no copy of a part's tets)."""
    src, sel = conn if isinstance(conn, tuple) else (conn, None)
    n = len(src) if sel is None else len(sel)
    f.write(_i(dim, tag, etype) + _u(n))
    k = src.shape[1]
    rows = np.empty((min(n, _CHUNK), k + 1), dtype="<u8")
    for lo in range(0, n, _CHUNK):
        c = src[lo : lo + _CHUNK] if sel is None else np.take(src, sel[lo : lo + _CHUNK], axis=0)  # (take: 4-7x a fancy index)
        r = rows[: len(c)]
        if np.ndim(elem_tags):
            np.add(elem_tags[lo : lo + _CHUNK], 1, out=r[:, 0], casting="unsafe", dtype=np.int64)
        else:
            r[:, 0] = np.arange(elem_tags + lo, elem_tags + lo + len(c), dtype=np.uint64)
        np.add(c, 1, out=r[:, 1:], casting="unsafe", dtype=np.int64)  # (1-based, in one pass)
        f.write(memoryview(r).cast("B"))


def _node_block(f, dim, tag, P, nodes):
    """One ``$Nodes`` block: ``nodes`` (ascending 0-based indices) of entity (dim, tag)."""
    f.write(_i(dim, tag, 0) + _u(len(nodes)))
    for lo in range(0, len(nodes), _CHUNK):
        f.write((np.asarray(nodes[lo : lo + _CHUNK], dtype="<u8") + 1).tobytes())
    for lo in range(0, len(nodes), _CHUNK):
        f.write(memoryview(np.ascontiguousarray(np.take(P, nodes[lo : lo + _CHUNK], axis=0), dtype="<f8")).cast("B"))


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False, partitions: int | np.ndarray | None = None) -> list[Path]:
    """Write binary MSH 4.1 with named physical groups; with ``partitions`` N (> 1) — or the
    part of each tet (n_tets,), e.g. a tiled run's pieces — as gmsh writes a partitioned mesh
    (see :func:`_partitioned`)."""
    from terramesh.check.topology import fault_tip_edges

    P, T, F = mesh.points, mesh.tets, mesh.boundary_faces
    tips = fault_tip_edges(mesh)
    mats = distinct_ids(mesh.materials)
    tags = np.unique(mesh.face_tags).tolist()
    lo, hi = axis_bounds(P)
    box = _d(*lo, *hi)
    split = None
    given = np.ndim(partitions) == 1
    if given or (partitions is not None and int(partitions) > 1):
        from concurrent.futures import ThreadPoolExecutor

        from terramesh.check.topology import face_owners

        # (the faces' owners on a second thread while METIS and the interfaces take this one:
        # NumPy's gathers and sorts run without the GIL)
        with ThreadPoolExecutor(2) as pool:
            owners = pool.submit(face_owners, T, F)
            parts = given_parts(partitions, mesh.n_tets) if given else partition(mesh, int(partitions))
            split = _partitioned(mesh, parts, int(parts.max(initial=0)) + 1, mats, tags, tips, box, owners, pool)
    with atomic(path, overwrite) as tmp, open(tmp, "wb") as f:
        tip_nodes = _head(f, mesh, mats, tags, tips, box)
        n = len(P)
        if split is None:
            f.write(b"$Nodes\n" + _u(1, n, 1, n))
            _node_block(f, 3, mats[0], P, np.arange(n))
            vol = [(m, np.arange(len(T)) if len(mats) == 1 else np.flatnonzero(mesh.materials == m)) for m in mats]
            surf = [(t, np.flatnonzero(mesh.face_tags == t)) for t in tags]
        else:
            f.write(split["entities"])
            f.write(b"$Nodes\n" + _u(len(split["nodes"]), n, 1, n))
            for dim, tag, nodes in split["nodes"]:
                _node_block(f, dim, tag, P, nodes)
            vol, surf = split["tets"], split["faces"]
        f.write(b"\n$EndNodes\n")
        n_el = len(T) + len(F) + sum(len(e) for e in tips.values()) + sum(len(v) for v in tip_nodes.values())
        f.write(b"$Elements\n" + _u(len(vol) + len(surf) + 2 * len(tips), n_el, 1, n_el))
        # Element tags keep the mesh's order (tets 1..n_tets, then the faces) though the blocks
        # group them by entity: a reader sorting by tag gets the tets back as they were.
        for ent, idx in vol:
            whole = len(idx) == len(T)  # (one block of every tet in order: tags 1..n, generated)
            _element_block(f, 3, ent, GMSH_TET, T if whole else (T, idx), 1 if whole else idx)
        for ent, idx in surf:
            _element_block(f, 2, ent, GMSH_TRI, (F, idx), idx + len(T))
        first = len(T) + len(F) + 1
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


def _head(f, mesh: TetMesh, mats, tags, tips, box) -> dict:
    """$MeshFormat, $PhysicalNames and the model's $Entities; returns the tip edges' nodes."""
    P = mesh.points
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
    return tip_nodes


def _partitioned(mesh: TetMesh, parts: np.ndarray, n: int, mats, tags, tips, box, owners, pool) -> dict:
    """The partitioned layout of gmsh's MSH 4.1 for ``parts`` (each tet's part, 0-based).

    Gmsh numbers partitions from 1. Each (partition, material) is a volume entity and each
    (partition, tag) a surface entity (a face goes with the tet it bounds), children of the
    model's entities carrying their physical groups, so a solver reading groups sees the whole
    mesh's. The interface — nodes shared by 2, 3 or 4+ partitions — is a surface, curve or
    point entity per set of partitions sharing it (as gmsh's partitioner makes them), without
    elements. Node tags are the global node ids (1-based); no ghost cells (gmsh's default).
    The buried fault edges stay on the model's curves and points, whole.
    """
    P, T = mesh.points, mesh.tets
    nm, nt = len(mats), max(len(tags), 1)
    vol_key = parts if nm == 1 else parts * nm + np.searchsorted(mats, mesh.materials)
    vol_runs = [(k, idx) for k, idx in enumerate(part_cells(vol_key, n * nm)) if len(idx)]
    lut3 = np.zeros(n * nm, np.int64)  # (volume entity tag of each key)
    lut3[[k for k, _ in vol_runs]] = max(mats) + 1 + np.arange(len(vol_runs))
    set_id, sets, home = node_parts(T, parts, len(P), [tuple(idx for k, idx in vol_runs if k // nm == p) for p in range(n)], pool)
    owner, _ = owners.result()
    face_key = parts[owner] * nt + np.searchsorted(tags, mesh.face_tags)
    face_runs = [(k, idx) for k, idx in enumerate(part_cells(face_key, n * nt)) if len(idx)] if len(owner) else []
    base2 = max(tags, default=0) + 1
    dims = np.array([max(0, 4 - len(s)) for s in sets], np.int64)  # (2 parts: a surface, 3: a curve, 4+: a point)
    first = {0: max(tips, default=0) + 1, 1: max(tips, default=0) + 1, 2: base2 + len(face_runs)}
    iface = np.zeros(len(sets), np.int64)
    for d in (0, 1, 2):
        sel = np.flatnonzero(dims == d)
        iface[sel] = first[d] + np.arange(len(sel))
    # Each node's entity: its interface's, else its part's volume of its (any) tet's material.
    if nm == 1:
        node_key = home
    else:
        mat = np.empty(len(P), np.int64)
        for c in range(4):  # (a column at a time: no 4x repeat of the keys)
            mat[T[:, c]] = vol_key % nm
        node_key = home * nm + mat
    # Entities as small codes (dim << 32) + tag: the volumes' then the interfaces'; a node's
    # entity index among them, in (dim, tag) order, groups the nodes in one stable sort.
    codes = np.r_[(3 << 32) + lut3[[k for k, _ in vol_runs]], (dims << 32) + iface]
    rank = np.empty(len(codes), np.int64)
    rank[np.argsort(codes)] = np.arange(len(codes))
    where = np.zeros(n * nm, np.int64)
    where[[k for k, _ in vol_runs]] = np.arange(len(vol_runs))
    node_ent = rank[np.where(set_id >= 0, len(vol_runs) + set_id, where[node_key])]
    ordered = np.sort(codes)
    node_blocks = [
        (int(ordered[j]) >> 32, int(ordered[j]) & 0xFFFFFFFF, idx) for j, idx in enumerate(part_cells(node_ent, len(codes))) if len(idx)
    ]

    def interface(j, d):
        where = _d(*P[np.flatnonzero(set_id == j)[0]]) if d == 0 else box
        return _i(int(iface[j]), 3, mats[0]) + _u(len(sets[j])) + _i(*[p + 1 for p in sets[j]]) + where + _u(0) + (_u(0) if d else b"")

    ent = bytearray(b"$PartitionedEntities\n" + _u(n) + _u(0))
    ent += _u(int((dims == 0).sum()), int((dims == 1).sum()), len(face_runs) + int((dims == 2).sum()), len(vol_runs))
    for d in (0, 1):
        for j in np.flatnonzero(dims == d):
            ent += interface(j, d)
    for j, (key, _) in enumerate(face_runs):
        k, t = divmod(key, nt)
        ent += _i(base2 + j, 2, tags[t]) + _u(1) + _i(k + 1) + box + _u(1) + _i(tags[t]) + _u(0)
    for j in np.flatnonzero(dims == 2):
        ent += interface(j, 2)
    for key, _ in vol_runs:
        k, m = divmod(key, nm)
        ent += _i(int(lut3[key]), 3, mats[m]) + _u(1) + _i(k + 1) + box + _u(1) + _i(mats[m]) + _u(0)
    ent += b"\n$EndPartitionedEntities\n"
    return {
        "entities": bytes(ent),
        "nodes": node_blocks,
        "tets": [(int(lut3[key]), idx) for key, idx in vol_runs],
        "faces": [(base2 + j, idx) for j, (_, idx) in enumerate(face_runs)],
    }


#: Nodes per element of the MSH element types a tet mesh file may hold; 4 and 11 (tet10, read
#: as its corner tets) are volumes, 2 and 9 triangles, 1/8 lines, 15 points.
_NODES = {1: 2, 2: 3, 4: 4, 8: 3, 9: 6, 11: 10, 15: 1}
_NAMES = {3: "quadrangle", 5: "hexahedron", 6: "prism", 7: "pyramid", 10: "quadrangle9", 12: "hexahedron27", 17: "hexahedron20"}


class _Cursor:
    """Values of one MSH 4.1 section in file order: binary (``<i4`` ints, size_t of the
    header's data size, ``<f8``) or ASCII (every token of the section as a float)."""

    def __init__(self, raw: bytes, pos: int, end: int | None, binary: bool, size_t: str, endian: str):
        self.raw, self.pos, self.binary = raw, pos, binary
        self.i4, self.st, self.f8 = np.dtype(f"{endian}i4"), np.dtype(f"{endian}{size_t}"), np.dtype(f"{endian}f8")
        if not binary:
            self.tok = np.array(raw[pos:end].split(), dtype=np.float64)
            self.i = 0

    def _take(self, dtype, n: int) -> np.ndarray:
        n = int(n)
        if n < 0:
            raise ValueError(f"negative count {n}")
        if self.binary:
            a = np.frombuffer(self.raw, dtype, n, self.pos)
            self.pos += n * dtype.itemsize
            return a
        a = self.tok[self.i : self.i + n]
        if len(a) != n:
            raise ValueError("section ends early")
        self.i += n
        return a

    def ints(self, n=1) -> np.ndarray:
        return self._take(self.i4, n).astype(np.int64)

    def sizes(self, n=1) -> np.ndarray:
        return self._take(self.st, n).astype(np.int64)

    def doubles(self, n=1) -> np.ndarray:
        return self._take(self.f8, n).astype(np.float64, copy=False)

    def int(self) -> int:
        return int(self.ints(1)[0])

    def size(self) -> int:
        return int(self.sizes(1)[0])


def _entities(c: _Cursor, partitioned: bool) -> dict:
    """{(dim, tag): (physical tags, partitions)} of an ``$Entities`` or ``$PartitionedEntities``
    section; for the latter also the ghost entities under key "ghosts"."""
    out = {}
    if partitioned:
        c.size()  # (number of partitions)
        n_ghost = c.size()
        out["ghosts"] = {int(t) for t in c.ints(2 * n_ghost)[0::2]}
    counts = c.sizes(4)
    for dim in range(4):
        for _ in range(int(counts[dim])):
            tag = c.int()
            parts = ()
            if partitioned:
                c.ints(2)  # (parent dim and tag)
                parts = tuple(c.ints(c.size()).tolist())
            c.doubles(3 if dim == 0 else 6)
            phys = tuple(c.ints(c.size()).tolist())
            if dim > 0:
                c.ints(c.size())  # (bounding entities)
            out[(dim, tag)] = (phys, parts)
    return out


def _nodes(c: _Cursor):
    n_blocks, n_nodes = c.size(), c.size()
    c.sizes(2)
    tags, xyz = [], []
    for _ in range(n_blocks):
        dim, _tag, parametric = c.ints(3).tolist()
        n = c.size()
        tags.append(c.sizes(n))
        width = 3 + (dim if parametric else 0)
        x = c.doubles(n * width).reshape(n, width)
        xyz.append(x[:, :3])
    tags = np.concatenate(tags) if tags else np.zeros(0, np.int64)
    if len(tags) != n_nodes:
        raise ValueError(f"{len(tags)} nodes in the blocks, {n_nodes} in the header")
    return tags, (np.concatenate(xyz) if xyz else np.zeros((0, 3)))


def _elements(c: _Cursor):
    """[(dim, entity tag, element type, element tags, node tags (n, k))] of ``$Elements``."""
    n_blocks = c.size()
    c.sizes(3)
    blocks = []
    for _ in range(n_blocks):
        dim, ent, etype = c.ints(3).tolist()
        n = c.size()
        k = _NODES.get(etype)
        if k is None:
            what = _NAMES.get(etype, f"element type {etype}")
            raise InputError(f"expected linear tetrahedra (and triangles, lines, points) in the .msh, found {what} elements")
        rows = c.sizes(n * (1 + k)).reshape(n, 1 + k)
        blocks.append((dim, ent, etype, rows[:, 0], rows[:, 1:]))
    return blocks


def _mesh_format(raw: bytes):
    """(version, binary, size_t dtype code, endianness prefix, offset after
    ``$EndMeshFormat``) of a MSH file's ``$MeshFormat`` section."""
    first = raw.index(b"\n") + 1
    fmt = raw[first : raw.index(b"\n", first)].split()
    version, binary, size = fmt[0].decode(), fmt[1] == b"1", int(fmt[2])
    pos = raw.index(b"\n", first) + 1
    endian = "<"
    if binary:
        one = raw[pos : pos + 4]
        endian = "<" if np.frombuffer(one, "<i4")[0] == 1 else ">"
        pos += 4
    pos = raw.index(b"$EndMeshFormat", pos) + len(b"$EndMeshFormat")
    return version, binary, {4: "u4", 8: "u8"}.get(size, "u8"), endian, pos


def _read41(path: Path, raw: bytes):
    """(physical names {(dim, tag): name}, entities {(dim, tag): (physical tags, partitions)}
    with "ghosts", nodes (tags, xyz), element blocks, ``$Terramesh`` text or None) of a MSH
    4.1 file, ours or any gmsh wrote (partitioned or not). Sections are read in order, the
    binary ones by parsing them (their bytes may hold anything, ``$`` included); unknown
    sections are skipped."""
    version, binary, size_t, endian, pos = _mesh_format(raw)
    names, ents, nodes, blocks, meta = {}, {}, None, [], None
    while True:
        start = raw.find(b"$", pos)
        if start < 0:
            break
        eol = raw.index(b"\n", start)
        name = raw[start + 1 : eol].strip().decode("ascii", errors="replace")
        body = eol + 1
        end_marker = f"$End{name}".encode()
        if name in ("Entities", "PartitionedEntities", "Nodes", "Elements"):
            end = None if binary else raw.index(end_marker, body)
            c = _Cursor(raw, body, end, binary, size_t, endian)
            if name == "Entities":
                ents.update(_entities(c, False))
            elif name == "PartitionedEntities":
                ents.update(_entities(c, True))
            elif name == "Nodes":
                nodes = _nodes(c)
            else:
                blocks = _elements(c)
            after = c.pos if binary else body
        else:
            after = body
        close = raw.index(end_marker, after)
        text = raw[body:close]
        if name == "PhysicalNames":
            for line in text.decode("utf-8").splitlines()[1:]:
                m = re.match(r'\s*(\d+)\s+(-?\d+)\s+"(.*)"\s*$', line)
                if m:
                    names[(int(m.group(1)), int(m.group(2)))] = m.group(3)
        elif name == "Terramesh":
            # (one JSON line as written; gmsh, re-saving a file, wraps it at 1024 characters)
            meta = text.replace(b"\r", b"").replace(b"\n", b"").decode("utf-8").strip()
        pos = close + len(end_marker)
    if nodes is None:
        raise InputError(f"expected a $Nodes section in '{path}', found none")
    return names, ents, nodes, blocks, meta


def _unique_nodes(path: Path, node_tags: np.ndarray, xyz: np.ndarray):
    """Nodes sorted by tag, each once (a node given twice must be at one place)."""
    order = np.argsort(node_tags, kind="stable")
    node_tags, xyz = node_tags[order], xyz[order]
    dup = np.flatnonzero(node_tags[1:] == node_tags[:-1])
    if len(dup):
        if np.any(xyz[dup] != xyz[dup + 1]):
            raise InputError(f"expected each node of '{path}' once, found node {int(node_tags[dup[0]])} at two places")
        keep = np.ones(len(node_tags), bool)
        keep[dup + 1] = False
        node_tags, xyz = node_tags[keep], xyz[keep]
    return node_tags, xyz


def _assemble(path: Path, names, ents, nodes, blocks, meta):
    """The TetMesh (and the tets' partitions, or None) of a parsed MSH 4.1 file."""
    node_tags, xyz = _unique_nodes(path, *nodes)

    def index(t):
        i = np.searchsorted(node_tags, t)
        i = np.minimum(i, len(node_tags) - 1)
        if t.size and np.any(node_tags[i] != t):
            raise InputError(f"expected every element's nodes in the $Nodes of '{path}', found an element on a missing node")
        return i

    ghosts = ents.get("ghosts", set())
    phys = {k: v for k, v in ents.items() if k != "ghosts"}
    vol, tri = [], []
    for dim, ent, etype, etags, conn in blocks:
        if dim == 3 and ent in ghosts:
            continue  # (ghost cells: copies of a neighbouring partition's tets)
        p, parts = phys.get((dim, ent), ((), ()))
        group = p[0] if p else (1 if dim == 3 else 0)
        if etype in (4, 11):
            vol.append((etags, conn[:, :4], group, parts[0] - 1 if len(parts) == 1 else -1))
        elif etype in (2, 9):
            tri.append((etags, conn[:, :3], group))
    if not vol:
        raise InputError(f"expected linear tetrahedra in '{path}', found none")
    etags = np.concatenate([v[0] for v in vol])
    o = np.argsort(etags, kind="stable")  # (element tags give the tets' order: ours write it)
    if np.any(etags[o][1:] == etags[o][:-1]):
        raise InputError(f"expected each tet of '{path}' once, found element {int(etags[o][1:][etags[o][1:] == etags[o][:-1]][0])} twice")
    tets = index(np.concatenate([v[1] for v in vol])[o])
    mats = np.concatenate([np.full(len(v[0]), v[2]) for v in vol])[o].astype(np.int32)
    part = np.concatenate([np.full(len(v[0]), v[3]) for v in vol])[o]
    if tri:
        ftags = np.concatenate([t[0] for t in tri])
        fo = np.argsort(ftags, kind="stable")
        faces = index(np.concatenate([t[1] for t in tri])[fo])
        tags = np.concatenate([np.full(len(t[0]), t[2]) for t in tri])[fo].astype(np.int32)
    else:
        faces, tags = np.zeros((0, 3), np.int64), np.zeros(0, np.int32)
    kw = parse_meta(meta)
    if meta is None:  # a foreign file: names from the physical groups
        kw["tag_names"] = {t: n for (d, t), n in names.items() if d == 2} or kw["tag_names"]
        kw["material_names"] = {t: n for (d, t), n in names.items() if d == 3} or kw["material_names"]
    partitioned = bool(np.all(part >= 0)) and any(len(v[1]) for v in phys.values())
    return TetMesh(xyz, tets, mats, faces, tags, **kw), (part if partitioned else None)


def read_partitioned(path: Path):
    """(TetMesh, partition of each tet or None) of a ``.msh``: MSH 4.1 (binary or ASCII,
    partitioned or not) by our reader; older versions through meshio (no partitions)."""
    path = Path(path)
    raw = path.read_bytes()
    if not raw.startswith(b"$MeshFormat"):
        raise InputError(f"expected a Gmsh .msh file at '{path}', found {raw[:20]!r}")
    try:
        version = raw[raw.index(b"\n") + 1 :].split(None, 1)[0].decode()
    except (ValueError, IndexError, UnicodeDecodeError):
        raise InputError(f"expected a MSH version after $MeshFormat in '{path}', found none") from None
    if version != "4.1":
        return _read_meshio(path, raw), None
    try:
        parsed = _read41(path, raw)
    except (ValueError, IndexError, KeyError, UnicodeDecodeError) as exc:
        raise InputError(f"expected a complete MSH 4.1 file at '{path}', found a truncated or corrupt one ({exc})") from None
    return _assemble(path, *parsed)


def read(path: Path) -> TetMesh:
    """Read a ``.msh`` (ours or any gmsh tet mesh, partitioned or not)."""
    return read_partitioned(path)[0]


def _read_meshio(path: Path, raw: bytes) -> TetMesh:
    """MSH 2.2 / 4.0 through meshio; names from the physical groups."""
    import meshio

    try:
        m = meshio.read(path, file_format="gmsh")
    except (Exception, SystemExit) as exc:  # meshio raises assorted errors, and exits on some
        raise InputError(f"expected a readable .msh at '{path}', found a corrupt file ({exc})") from None
    m_meta = re.search(rb"\$Terramesh\n(.*?)\n\$EndTerramesh", raw, re.S)
    mesh = from_meshio(m, path, "gmsh:physical", "gmsh:physical", m_meta.group(1).decode() if m_meta else None)
    if not m_meta:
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
