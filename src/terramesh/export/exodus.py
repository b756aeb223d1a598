"""Exodus II (``.exo``, ``.e``), through netCDF4: what MOOSE, Trilinos/Sierra, Cubit-based
PyLith workflows and ParaView read.

- One element block per material (``TETRA4``, id = material id, named after the layer), the
  elements numbered block after block.
- One side set per tag (id = tag id, named ``top``, ``bottom``, ..., ``horizon_<layer>``,
  ``fault_<name>``): each face as (element, side) of the tet that holds it — on an interior
  surface (a fault, a horizon) the tet on the side its normal points away from, as written.
  Exodus TETRA sides: 1 = nodes 1-2-4, 2 = 2-3-4, 3 = 1-4-3, 4 = 1-3-2.
- One node set per tag (the faces' nodes), same id and name, and one per fault with buried
  edges (``fault_<name>_edges``, id = the fault's tag id + 10000).
- Coordinates in the mesh CRS (m); the CRS (WKT) and terramesh's provenance JSON in the info
  records (80-character lines), a QA record naming terramesh.

netCDF4 is a declared dependency (Exodus II is netCDF-3/4 underneath); the layout follows the
Exodus II API's names (``connect1``, ``eb_prop1``, ``elem_ss1`` ...), which VTK's
``vtkExodusIIReader`` and meshio read.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from terramesh.errors import InputError
from terramesh.export._atomic import atomic
from terramesh.export._meta import distinct_ids, meta_json, parse_meta
from terramesh.records import TetMesh

#: Exodus TETRA4 side numbering (0-based node triples of each side 1..4).
EXODUS_TET_SIDES = np.array([[0, 1, 3], [1, 2, 3], [0, 3, 2], [0, 2, 1]])
#: Node-set ids of the faults' buried edges: the fault's tag id plus this.
EDGE_SET_OFFSET = 10_000
LEN_NAME = 33
LEN_LINE = 81


def _names(strings: list[str], width: int) -> np.ndarray:
    """Fixed-width char arrays (n, width), NUL-padded, as Exodus stores names."""
    out = np.zeros((max(len(strings), 1), width), "S1")
    for i, s in enumerate(strings):
        b = s.encode("utf-8")[: width - 1]
        out[i, : len(b)] = np.frombuffer(b, "S1")
    return out[: len(strings)]


def _lines(text: str, width: int = LEN_LINE - 1) -> list[str]:
    return [text[i : i + width] for i in range(0, len(text), width)] or [""]


#: Rows per chunk written to netCDF (bounded temporaries).
_ROWS = 1 << 20


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False) -> list[Path]:
    """Write Exodus II (netCDF4 classic model, 64-bit floats)."""
    from concurrent.futures import ThreadPoolExecutor

    import netCDF4

    from terramesh.check.topology import face_owners, fault_tip_edges

    T = mesh.tets
    mats = distinct_ids(mesh.materials)
    tags = [int(t) for t in np.unique(mesh.face_tags)]
    order = np.argsort(mesh.materials, kind="stable") if len(mats) > 1 else None  # (elements block after block)
    tips = fault_tip_edges(mesh)
    info = ["terramesh mesh; CRS (WKT) then provenance (JSON) follow, split in lines of 80"]
    info += ["crs_wkt: " + (mesh.crs.to_wkt() if mesh.crs is not None else "")]
    info = [ln for text in info for ln in _lines(text)]
    meta_lines = _lines("terramesh-meta: " + meta_json(mesh).replace("\n", " "))
    info += meta_lines
    # (the faces' owners on a second thread while the coordinates and blocks are written:
    # NumPy's gathers and sorts run without the GIL)
    with ThreadPoolExecutor(1) as pool, atomic(path, overwrite) as tmp:
        owners = pool.submit(face_owners, T, mesh.boundary_faces, local=EXODUS_TET_SIDES)
        ds = netCDF4.Dataset(tmp, "w", format="NETCDF4_CLASSIC")
        try:
            _header(ds, mesh, info, len(mats))
            _blocks(ds, mesh, mats)
            # The element number map: each Exodus element's tet index + 1 (blocks regroup the
            # tets by material; reading restores the mesh's own order from it).
            enm = ds.createVariable("elem_num_map", "i4", ("num_elem",))
            for lo in range(0, len(T), _ROWS):
                hi = min(lo + _ROWS, len(T))
                enm[lo:hi] = (np.arange(lo, hi) if order is None else order[lo:hi]).astype(np.int32) + 1
            owner, side = owners.result()
            if order is None:  # (one block: the Exodus numbering is the mesh's)
                elem = owner + 1
            else:
                position = np.empty(len(T), np.int64)
                position[order] = np.arange(len(T))  # tet -> its 0-based Exodus element number
                elem = position[owner] + 1
                del position
            _sets(ds, mesh, tags, elem, side + 1, tips)
        finally:
            ds.close()
    return [path]


def _header(ds, mesh: TetMesh, info: list[str], n_blocks: int) -> None:
    """Global attributes, dimensions, QA and info records, coordinates."""
    P = mesh.points
    ds.api_version = np.float32(8.11)
    ds.version = np.float32(8.11)
    ds.floating_point_word_size = np.int32(8)
    ds.file_size = np.int32(1)
    ds.maximum_name_length = np.int32(LEN_NAME - 1)
    ds.title = f"terramesh {mesh.meta.get('terramesh_version', '')}"
    for name, size in (("len_string", LEN_NAME), ("len_name", LEN_NAME), ("len_line", LEN_LINE), ("four", 4)):
        ds.createDimension(name, size)
    ds.createDimension("time_step", None)
    for name, size in (("num_dim", 3), ("num_nodes", len(P)), ("num_elem", len(mesh.tets)), ("num_el_blk", n_blocks)):
        ds.createDimension(name, size)
    ds.createDimension("num_info", len(info))
    ds.createDimension("num_qa_rec", 1)
    ds.createVariable("time_whole", "f8", ("time_step",))
    qa = ds.createVariable("qa_records", "S1", ("num_qa_rec", "four", "len_string"))
    qa[0] = _names(["terramesh", str(mesh.meta.get("terramesh_version", "")), time.strftime("%Y-%m-%d"), "00:00:00"], LEN_NAME)
    ds.createVariable("info_records", "S1", ("num_info", "len_line"))[:] = _names(info, LEN_LINE)
    ds.createVariable("coor_names", "S1", ("num_dim", "len_name"))[:] = _names(["x", "y", "z"], LEN_NAME)
    for k, axis in enumerate("xyz"):
        ds.createVariable(f"coord{axis}", "f8", ("num_nodes",))[:] = P[:, k]


def _blocks(ds, mesh: TetMesh, mats: list[int]) -> None:
    """One TETRA4 element block per material, its id the material id, named."""
    ds.createVariable("eb_status", "i4", ("num_el_blk",))[:] = np.ones(len(mats), np.int32)
    prop = ds.createVariable("eb_prop1", "i4", ("num_el_blk",))
    prop.setncattr("name", "ID")
    prop[:] = np.array(mats, np.int32)
    ds.createVariable("eb_names", "S1", ("num_el_blk", "len_name"))[:] = _names(
        [mesh.material_names.get(m, f"material_{m}") for m in mats], LEN_NAME
    )
    for i, m in enumerate(mats, start=1):
        # (in tet order: the block's slice of the order; written a chunk at a time, so the
        # 1-based int32 copy never exists whole)
        sel = None if len(mats) == 1 else np.flatnonzero(mesh.materials == m)
        n = len(mesh.tets) if sel is None else len(sel)
        ds.createDimension(f"num_el_in_blk{i}", n)
        ds.createDimension(f"num_nod_per_el{i}", 4)
        c = ds.createVariable(f"connect{i}", "i4", (f"num_el_in_blk{i}", f"num_nod_per_el{i}"))
        c.setncattr("elem_type", "TETRA")  # (meshio knows TETRA, not TETRA4; VTK both)
        for lo in range(0, n, _ROWS):
            rows = mesh.tets[lo : lo + _ROWS] if sel is None else mesh.tets[sel[lo : lo + _ROWS]]
            c[lo : lo + len(rows)] = rows.astype(np.int32) + 1


def _sets(ds, mesh: TetMesh, tags: list[int], elem: np.ndarray, side: np.ndarray, tips: dict) -> None:
    """The side sets (one per tag) and node sets (per tag, and per fault's buried edges)."""
    from terramesh.check.topology import marked

    names = mesh.tag_names
    if tags:
        ds.createDimension("num_side_sets", len(tags))
        ds.createVariable("ss_status", "i4", ("num_side_sets",))[:] = np.ones(len(tags), np.int32)
        prop = ds.createVariable("ss_prop1", "i4", ("num_side_sets",))
        prop.setncattr("name", "ID")
        prop[:] = np.array(tags, np.int32)
        ds.createVariable("ss_names", "S1", ("num_side_sets", "len_name"))[:] = _names([names.get(t, f"tag_{t}") for t in tags], LEN_NAME)
        for i, t in enumerate(tags, start=1):
            sel = mesh.face_tags == t
            ds.createDimension(f"num_side_ss{i}", int(sel.sum()))
            ds.createVariable(f"elem_ss{i}", "i4", (f"num_side_ss{i}",))[:] = elem[sel].astype(np.int32)
            ds.createVariable(f"side_ss{i}", "i4", (f"num_side_ss{i}",))[:] = side[sel].astype(np.int32)
    n = mesh.n_points
    node_sets = [(t, names.get(t, f"tag_{t}"), marked(mesh.boundary_faces[mesh.face_tags == t], n)) for t in tags]
    node_sets += [(t + EDGE_SET_OFFSET, f"{names[t]}_edges", np.unique(e)) for t, e in tips.items()]
    if node_sets:
        ds.createDimension("num_node_sets", len(node_sets))
        ds.createVariable("ns_status", "i4", ("num_node_sets",))[:] = np.ones(len(node_sets), np.int32)
        prop = ds.createVariable("ns_prop1", "i4", ("num_node_sets",))
        prop.setncattr("name", "ID")
        prop[:] = np.array([s[0] for s in node_sets], np.int32)
        ds.createVariable("ns_names", "S1", ("num_node_sets", "len_name"))[:] = _names([s[1] for s in node_sets], LEN_NAME)
        for i, (_, _, nodes) in enumerate(node_sets, start=1):
            ds.createDimension(f"num_nod_ns{i}", len(nodes))
            ds.createVariable(f"node_ns{i}", "i4", (f"num_nod_ns{i}",))[:] = nodes.astype(np.int32) + 1


def _strings(var) -> list[str]:
    a = np.asarray(var[:])
    return [b"".join(row.tolist()).split(b"\0", 1)[0].decode("utf-8", "replace") for row in a.reshape(len(a), -1)]


def _side_sets(v, T: np.ndarray):
    """The faces of every side set (as the (element, side) pairs name them), their tag ids
    and the sets' names: ([(k, 3)], [(k,)], {id: name})."""
    faces, ftags, tag_names = [], [], {}
    if "ss_prop1" not in v:
        return faces, ftags, tag_names
    sids = np.asarray(v["ss_prop1"][:], np.int32)
    snames = _strings(v["ss_names"]) if "ss_names" in v else [f"tag_{s}" for s in sids]
    for i, (sid, sname) in enumerate(zip(sids, snames, strict=True), start=1):
        el = np.asarray(v[f"elem_ss{i}"][:], np.int64) - 1
        sd = np.asarray(v[f"side_ss{i}"][:], np.int64) - 1
        faces.append(np.take_along_axis(T[el], EXODUS_TET_SIDES[sd], axis=1))
        ftags.append(np.full(len(el), sid, np.int32))
        tag_names[int(sid)] = sname
    return faces, ftags, tag_names


def _foreign_names(names: dict, info: str, tag_names: dict, ids, bnames) -> dict:
    """For a file terramesh did not write: names from its side sets and blocks, and the CRS
    from a ``crs_wkt:`` info record if there is one."""
    names["tag_names"] = tag_names or names["tag_names"]
    names["material_names"] = {int(i): n for i, n in zip(ids, bnames, strict=True)}
    crs_text = info.split("crs_wkt: ", 1)[1].split("terramesh-meta", 1)[0] if "crs_wkt: " in info else ""
    if crs_text.strip():
        from pyproj import CRS

        names["crs"] = CRS.from_wkt(crs_text)
    return names


def read(path: Path) -> TetMesh:
    """Read an Exodus II file of TETRA4 blocks (ours, or another tool's: then names from the
    block and side-set names)."""
    import netCDF4

    try:
        ds = netCDF4.Dataset(path, "r")
    except OSError as exc:
        raise InputError(f"expected an Exodus II (netCDF) file at '{path}', found an unreadable one ({exc})") from None
    try:
        v = ds.variables
        if "coordx" in v:
            P = np.column_stack([np.asarray(v[f"coord{a}"][:], np.float64) for a in "xyz"])
        elif "coord" in v:
            P = np.asarray(v["coord"][:], np.float64).T
        else:
            raise InputError(f"expected Exodus coordinates (coordx/coord) in '{path}', found none")
        ids = np.asarray(v["eb_prop1"][:], np.int32)
        bnames = _strings(v["eb_names"]) if "eb_names" in v else [f"material_{i}" for i in ids]
        blocks, mats = [], []
        for i, mid in enumerate(ids, start=1):
            c = v[f"connect{i}"]
            kind = str(getattr(c, "elem_type", "")).upper()
            if not kind.startswith("TET") or c.shape[1] < 4:
                raise InputError(f"expected tetrahedral element blocks in '{path}', found block {mid} of '{kind}'")
            blocks.append(np.asarray(c[:], np.int64)[:, :4] - 1)
            mats.append(np.full(len(blocks[-1]), mid, np.int32))
        T = np.concatenate(blocks)
        emap = np.asarray(v["elem_num_map"][:], np.int64) - 1 if "elem_num_map" in v else None
        ours = emap is not None and np.array_equal(np.sort(emap), np.arange(len(T)))
        faces, ftags, tag_names = _side_sets(v, T)
        info = "".join(_strings(v["info_records"])) if "info_records" in v else ""
    finally:
        ds.close()
    M = np.concatenate(mats)
    if ours:  # back to the mesh's own tet order
        inverse = np.empty_like(emap)
        inverse[emap] = np.arange(len(emap))
        T, M = T[inverse], M[inverse]
    meta_text = info.split("terramesh-meta: ", 1)[1] if "terramesh-meta: " in info else None
    names = parse_meta(meta_text)
    if meta_text is None:
        names = _foreign_names(names, info, tag_names, ids, bnames)
    return TetMesh(
        P,
        T,
        M,
        np.concatenate(faces) if faces else np.zeros((0, 3), np.int64),
        np.concatenate(ftags) if ftags else np.zeros(0, np.int32),
        **names,
    )
