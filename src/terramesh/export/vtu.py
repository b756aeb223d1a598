"""VTK XML unstructured grid (``.vtu``), written by hand for speed.

Layout (what a ParaView user opens): ``OUT.vtu`` holds the volume only — the tets (VTK type
10), cell data ``material`` (Int32) and ``material_name`` (String) — and its companion
``OUT_faces.vtu`` the tagged faces: the outer boundary, faults and horizons as triangles (type
5) on the nodes they use, with cell data ``boundary_tag`` (Int32) and ``tag_name`` (String) and
point data ``bulk_node_ids`` (Int64, each node's index in ``OUT.vtu``). Both carry field data
``crs_wkt``, ``terramesh`` (JSON provenance), ``material_names`` / ``tag_names`` (String, the
names in id order, beside Int32 ``material_ids`` / ``tag_ids``); the volume names its companion
in ``faces_file``. VTK ``String`` arrays are what ParaView shows as text (spreadsheet view,
Information panel, categorical colouring); meshio 5.3 refuses any file holding one, so meshio
users read the ``.msh`` or ``.exo`` instead (DESIGN.md). Reading keeps the older one-file
layout (tets, then faces, in one grid) working.

Binary data is appended after the XML, raw (default; the arrays are written straight from
memory, no copies) or zlib-compressed in 1 MiB blocks (compressed on two threads: zlib
releases the GIL). meshio's writer builds a full copy of every array and its compressed mode
is single-threaded, which is why this format is ours (DESIGN.md).
"""

from __future__ import annotations

import re
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from terramesh.check.topology import marked
from terramesh.errors import InputError, MeshingError
from terramesh.export._atomic import atomic, transaction
from terramesh.export._direct import StreamingFile
from terramesh.export._meta import crs_wkt, meta_json, parse_meta
from terramesh.records import TetMesh, index_dtype
from terramesh.resources import release_freed_memory

VTK_TETRA, VTK_TRIANGLE = 10, 5
_BLOCK = 1 << 20
_VTK_TYPES = {
    np.dtype(np.float64): "Float64",
    np.dtype(np.float32): "Float32",
    np.dtype(np.int32): "Int32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.uint8): "UInt8",
    np.dtype(np.uint64): "UInt64",
}
_NP_TYPES = {v: k for k, v in _VTK_TYPES.items()} | {"String": np.dtype(np.uint8)}


def faces_path(path: Path) -> Path:
    """The companion of ``OUT.vtu`` holding its tagged faces: ``OUT_faces.vtu``."""
    path = Path(path)
    return path.with_name(f"{path.stem}_faces.vtu")


class _Array:
    """An appended array given as a list of contiguous chunks (written without concatenation).

    ``vtk_type`` "String" marks bytes holding NUL-terminated UTF-8 strings (VTK's layout);
    ``tuples`` is written for field data, whose length no piece gives."""

    def __init__(self, name, dtype, ncomp, chunks, nbytes, vtk_type=None, tuples=None):
        self.name, self.dtype, self.ncomp, self.chunks, self.nbytes = name, np.dtype(dtype), ncomp, chunks, nbytes
        self.vtk_type = vtk_type or _VTK_TYPES[self.dtype]
        self.tuples = tuples


def _chunked(arrays):
    """Split arrays into flat chunks of at most _BLOCK bytes each (views, no copies; a 1-D
    array as it is, e.g. one material's broadcast id: its chunks are made contiguous one at
    a time where they are written)."""
    for a in arrays:
        flat = a if a.ndim == 1 else np.ascontiguousarray(a).reshape(-1)
        step = max(1, _BLOCK // max(flat.itemsize, 1))
        for lo in range(0, len(flat), step):
            yield flat[lo : lo + step]


def _offsets(n: int, k: int, dtype):
    """Offsets of ``n`` cells of ``k`` nodes each, generated chunk by chunk (k, 2k, ..., nk)."""
    step = _BLOCK // np.dtype(dtype).itemsize
    for lo in range(0, n, step):
        yield (np.arange(lo + 1, min(lo + step, n) + 1, dtype=dtype) * k)


def _const(value, count: int, dtype):
    step = _BLOCK // np.dtype(dtype).itemsize
    for lo in range(0, count, step):
        yield np.full(min(step, count - lo), value, dtype=dtype)


def _field(name, values, rows: int, what: str):
    """An extra data array: ``values`` (rows, k) or (rows,)."""
    v = np.asarray(values)
    if v.ndim == 1:
        v = v[:, None]
    if len(v) != rows:
        raise InputError(f"expected {rows} rows ({what}) for field '{name}', found {len(v)}")
    if v.dtype not in _VTK_TYPES:
        v = v.astype(np.float64)
    v = np.ascontiguousarray(v)
    return _Array(name, v.dtype, v.shape[1], lambda v=v: _chunked([v]), v.nbytes)


def _strings(name: str, values: list[str]) -> _Array:
    """A field-data String array (NUL-terminated UTF-8, VTK's layout)."""
    data = np.frombuffer(b"".join(s.encode("utf-8") + b"\0" for s in values), np.uint8)
    return _Array(name, np.uint8, 1, lambda: _chunked([data]), data.nbytes, "String", len(values))


def _cell_strings(name: str, ids: np.ndarray, names: dict, default: str) -> _Array:
    """A String cell array naming each cell's id (``names[id]``, else ``default.format(id)``),
    built chunk by chunk from a byte table of the ids present (no Python loop over cells)."""
    ids = np.asarray(ids)
    dense = bool(len(ids)) and ids.min() >= 0 and ids.max() < 1 << 20
    if ids.ndim == 1 and len(ids) > 1 and ids.strides == (0,):  # (one id broadcast: records.one_material)
        keys, counts = ids[:1].astype(np.int64), np.array([len(ids)], np.int64)
    elif dense:  # (a chunk at a time: bincount copies its input to int64, 8 B a cell)
        top = int(ids.max()) + 1
        counts = sum((np.bincount(ids[lo : lo + _BLOCK], minlength=top) for lo in range(0, len(ids), _BLOCK)), np.zeros(top, np.int64))
        keys = np.flatnonzero(counts)
        counts = counts[keys]
    else:
        keys, counts = np.unique(ids, return_counts=True)
    enc = [names.get(int(k), default.format(int(k))).encode("utf-8") + b"\0" for k in keys]
    lens = np.array([len(e) for e in enc], np.int64)
    width = int(lens.max(initial=1))
    table = np.zeros((len(keys), width), np.uint8)
    for i, e in enumerate(enc):  # (one row per distinct id: a handful)
        table[i, : len(e)] = np.frombuffer(e, np.uint8)
    nbytes = int(counts @ lens)
    step = max(1, (4 * _BLOCK) // width)
    if len(keys) <= 1:  # one material (the common case): the same bytes repeated

        def chunks():
            for lo in range(0, len(ids), step):
                yield np.tile(table[0], min(step, len(ids) - lo))

        return _Array(name, np.uint8, 1, chunks, nbytes, "String")
    if dense:
        lut = np.zeros(int(keys.max()) + 1, np.intp)
        lut[keys] = np.arange(len(keys))
    same = bool(np.all(lens == width))
    # Equal lengths: each cell's string is one row of the table, gathered as 8/4/2/1-byte
    # words rather than byte by byte; otherwise the rows' used bytes through a mask.
    word = next(w for w in (8, 4, 2, 1) if width % w == 0) if same else 1
    words = table.view(f"<u{word}")
    mask = np.arange(width) < lens[:, None]

    def chunks():
        for lo in range(0, len(ids), step):
            part = ids[lo : lo + step]
            r = lut[part] if dense else np.searchsorted(keys, part)
            yield (words[:, 0].take(r) if words.shape[1] == 1 else words[r]) if same else table[r][mask[r]]

    return _Array(name, np.uint8, 1, chunks, nbytes, "String")


def _names(kind: str, names: dict) -> list[_Array]:
    """``<kind>_names`` (String) and ``<kind>_ids`` (Int32), the names in id order."""
    ids = np.array(sorted(names), np.int32)
    return [
        _strings(f"{kind}_names", [names[int(i)] for i in ids]),
        _Array(f"{kind}_ids", np.int32, 1, lambda: [ids], ids.nbytes, tuples=len(ids)),
    ]


def _encode(arrays, zl: bool, level: int) -> dict:
    """Each array's zlib blocks (compressed on two threads), or {} for raw data."""
    if not zl:
        return {}
    encoded = {}
    with ThreadPoolExecutor(max_workers=2) as pool:
        for arr in arrays:
            chunks = _rechunk(arr.chunks(), _BLOCK)
            encoded[id(arr)] = list(pool.map(lambda c: zlib.compress(memoryview(np.ascontiguousarray(c)).cast("B"), level), chunks))
    return encoded


def _write_grid(path, overwrite, *, field, points, cells, pdata, cdata, n_points, n_cells, zl, level, scalars, direct=False) -> None:
    """One VTK XML unstructured grid: ``cells`` = [connectivity, offsets, types] arrays
    (``direct``: past the page cache, :class:`~terramesh.export._direct.StreamingFile`)."""
    arrays = [*field, points, *cells, *pdata, *cdata]
    # Offsets within the appended block need each array's stored size: for zlib that is only
    # known after compressing, so compressed arrays are produced first and kept.
    encoded = _encode(arrays, zl, level)
    offset, offsets = 0, {}
    for arr in arrays:
        offsets[id(arr)] = offset
        if zl:
            blocks = encoded[id(arr)]
            offset += 8 * (3 + len(blocks)) + sum(len(b) for b in blocks)
        else:
            offset += 8 + arr.nbytes

    def da(arr, tag="DataArray"):
        tag = "Array" if arr.vtk_type == "String" else tag
        return (
            f"<{tag} type={quoteattr(arr.vtk_type)} Name={quoteattr(arr.name)}"
            + (f' NumberOfTuples="{arr.tuples}"' if arr.tuples is not None else "")
            + (f' NumberOfComponents="{arr.ncomp}"' if arr.ncomp > 1 else "")
            + f' format="appended" offset="{offsets[id(arr)]}"/>'
        )

    def section(tag, items, attrs=""):
        return f"      <{tag}{attrs}>\n" + "".join(f"        {da(a)}\n" for a in items) + f"      </{tag}>\n" if items else ""

    header = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64"'
        + (' compressor="vtkZLibDataCompressor"' if zl else "")
        + ">\n  <UnstructuredGrid>\n    <FieldData>\n"
        + "".join(f"      {da(a, 'Array')}\n" for a in field)
        + "    </FieldData>\n"
        + f'    <Piece NumberOfPoints="{n_points}" NumberOfCells="{n_cells}">\n'
        + section("PointData", pdata)
        + f"      <Points>\n        {da(points)}\n      </Points>\n"
        + section("Cells", cells)
        + section("CellData", cdata, f" Scalars={quoteattr(scalars)}")
        + "    </Piece>\n  </UnstructuredGrid>\n"
        '  <AppendedData encoding="raw">\n   _'
    )
    with atomic(path, overwrite) as tmp, StreamingFile(tmp) if direct else open(tmp, "wb", buffering=0) as f:
        f.write(header.encode("utf-8"))
        for arr in arrays:
            if zl:
                blocks = encoded[id(arr)]
                last = arr.nbytes - _BLOCK * (len(blocks) - 1) if blocks else 0
                f.write(np.array([len(blocks), _BLOCK, last] + [len(b) for b in blocks], dtype="<u8").tobytes())
                for b in blocks:
                    f.write(b)
            else:
                f.write(np.uint64(arr.nbytes).tobytes())
                for c in arr.chunks():
                    f.write(memoryview(np.ascontiguousarray(c)).cast("B"))
        f.write(b"\n  </AppendedData>\n</VTKFile>\n")


def _common_field(mesh: TetMesh) -> list[_Array]:
    return [
        _strings("crs_wkt", [crs_wkt(mesh)]),
        _strings("terramesh", [meta_json(mesh)]),
        *_names("material", mesh.material_names),
        *_names("tag", mesh.tag_names),
    ]


def write(
    mesh: TetMesh,
    path: Path,
    *,
    overwrite: bool = False,
    compression: str | None = None,
    level: int = 1,
    point_data: dict | None = None,
    cell_data: dict | None = None,
    face_data: dict | None = None,
    faces: bool = True,
    direct: bool = False,
) -> list[Path]:
    """Write ``path`` (.vtu, the tets) and, with ``faces``, ``OUT_faces.vtu`` (the tagged faces).

    Parameters
    ----------
    compression : None or "zlib"
        None (default): raw appended binary, fastest. ``"zlib"``: VTK zlib blocks.
    level : int
        zlib level (1 = fastest).
    point_data : dict, optional
        ``{name: (n_points, k) array}`` extra nodal fields (volume file).
    cell_data : dict, optional
        ``{name: (n_tets, k) array}`` extra tet fields. Six-component fields are symmetric
        tensors in ParaView's order XX, YY, ZZ, XY, YZ, XZ.
    face_data : dict, optional
        ``{name: (n_faces, k) array}`` extra fields of the faces (companion file), in
        ``mesh.boundary_faces`` order.
    faces : bool
        Write the companion (default). False: the volume file only (e.g. a partition's piece).
    direct : bool
        Write the volume file past the page cache where the file system allows it (a tiled
        run's pieces: :mod:`terramesh.export._direct`); the bytes are the same.

    Returns
    -------
    list of Path
        ``[path, faces_path(path)]`` (or ``[path]``).
    """
    if compression not in (None, "none", "raw", "zlib"):
        raise InputError(f"expected vtu compression 'raw' or 'zlib', found {compression!r}")
    zl = compression == "zlib"
    T = mesh.tets
    nt = len(T)
    idt = np.dtype(np.int64) if 4 * nt >= np.iinfo(np.int32).max else np.dtype(T.dtype)
    cells = [
        _Array("connectivity", idt, 1, lambda: _chunked([T.astype(idt, copy=False)]), 4 * nt * idt.itemsize),
        _Array("offsets", idt, 1, lambda: _offsets(nt, 4, idt), nt * idt.itemsize),
        _Array("types", np.uint8, 1, lambda: _const(VTK_TETRA, nt, np.uint8), nt),
    ]
    mats = np.asarray(mesh.materials, np.int32)
    cdata = [
        _Array("material", np.int32, 1, lambda: _chunked([mats]), 4 * nt),
        _cell_strings("material_name", mats, mesh.material_names, "material_{}"),
        *(_field(k, v, nt, "one per tet") for k, v in (cell_data or {}).items()),
    ]
    pdata = [_field(k, v, mesh.n_points, "one per node") for k, v in (point_data or {}).items()]
    companion = faces_path(path)
    field = _common_field(mesh) + ([_strings("faces_file", [companion.name])] if faces else [])
    points = _Array("Points", np.float64, 3, lambda: _chunked([mesh.points]), mesh.points.nbytes)
    with transaction():  # (both files, or neither; the faces first: their temporaries then meet the validation's smallest, run beside)
        if faces:
            write_faces(mesh, companion, overwrite=overwrite, compression=compression, level=level, face_data=face_data, volume=path.name)
            # (its freed temporaries, ~37 MB at 513², back to the system now, not whenever the
            # validation beside it next trims the heap: that moved the run's peak up to 26 MB)
            release_freed_memory()
        _write_grid(
            path, overwrite, field=field, points=points, cells=cells, pdata=pdata, cdata=cdata,
            n_points=mesh.n_points, n_cells=nt, zl=zl, level=level, scalars="material", direct=direct,
        )  # fmt: skip
    return [path, companion] if faces else [path]


def write_faces(
    mesh: TetMesh,
    path: Path,
    *,
    overwrite: bool = False,
    compression: str | None = None,
    level: int = 1,
    face_data: dict | None = None,
    volume: str = "",
    faces: np.ndarray | None = None,
    tags: np.ndarray | None = None,
    points: tuple | None = None,
) -> list[Path]:
    """Write the tagged faces of ``mesh`` as their own ``.vtu`` (see the module docstring).

    ``faces`` (k, 3) and ``tags`` (k,) replace the mesh's own, and ``points`` = (ids (n,)
    ascending, xyz (n, 3)) gives the coordinates of every node they use by global id, for a
    caller that holds no whole mesh (a tiled run's driver: ``mesh`` then carries the names,
    CRS and provenance only)."""
    zl = compression == "zlib"
    F = np.asarray(mesh.boundary_faces if faces is None else faces)
    # The nodes used, ascending, and each face's local ids: by marking, not np.unique's sort
    # (an argsort, a sorted copy and the inverse of every id: ~80 MB a million faces).
    nodes = marked(F, int(F.max()) + 1) if F.size else np.zeros(0, np.int64)
    nf = len(F)
    # (offsets and connectivity of one type, as VTK keeps them: int32 while both fit)
    idt = np.dtype(np.int64) if 3 * nf >= np.iinfo(np.int32).max else index_dtype(len(nodes))
    lut = np.zeros(len(nodes) and int(nodes[-1]) + 1, idt)
    lut[nodes] = np.arange(len(nodes), dtype=idt)
    local = lut[F.reshape(-1, 3)]
    del lut
    cells = [
        _Array("connectivity", idt, 1, lambda: _chunked([local]), local.nbytes),
        _Array("offsets", idt, 1, lambda: _offsets(nf, 3, idt), idt.itemsize * nf),
        _Array("types", np.uint8, 1, lambda: _const(VTK_TRIANGLE, nf, np.uint8), nf),
    ]
    tags = np.asarray(mesh.face_tags if tags is None else tags, np.int32)
    cdata = [
        _Array("boundary_tag", np.int32, 1, lambda: _chunked([tags]), 4 * nf),
        _cell_strings("tag_name", tags, mesh.tag_names, "tag_{}"),
        *(_field(k, v, nf, "one per face") for k, v in (face_data or {}).items()),
    ]
    bulk = nodes.astype(np.int64, copy=False)
    pdata = [_Array("bulk_node_ids", np.int64, 1, lambda: [bulk], bulk.nbytes)]
    if points is None:
        xyz = np.ascontiguousarray(np.take(np.asarray(mesh.points), nodes, axis=0))
    else:
        ids, at = np.asarray(points[0]), np.asarray(points[1])
        where = np.searchsorted(ids, nodes)
        if np.any(where >= len(ids)) or not np.array_equal(ids[np.minimum(where, len(ids) - 1)], nodes):
            raise MeshingError("expected the coordinates of every face node, found faces on nodes without them")
        xyz = np.ascontiguousarray(at[where])
    points = _Array("Points", np.float64, 3, lambda: _chunked([xyz]), xyz.nbytes)
    field = _common_field(mesh) + [_strings("volume_file", [volume])]
    _write_grid(
        path, overwrite, field=field, points=points, cells=cells, pdata=pdata, cdata=cdata,
        n_points=len(nodes), n_cells=nf, zl=zl, level=level, scalars="boundary_tag",
    )  # fmt: skip
    return [path]


def _rechunk(chunks, size):
    """Regroup a stream of arrays into byte blocks of exactly ``size`` (the last shorter)."""
    buf = bytearray()
    for c in chunks:
        buf += memoryview(np.ascontiguousarray(c)).cast("B")
        while len(buf) >= size:
            yield bytes(buf[:size])
            del buf[:size]
    if buf:
        yield bytes(buf)


# ---------------------------------------------------------------------------------------------

_ARRAY = re.compile(
    r'<(?:Data)?Array type="(\w+)" Name="([^"]+)"(?: NumberOfTuples="(\d+)")?(?: NumberOfComponents="(\d+)")? '
    r'format="appended" offset="(\d+)"/>'
)


def _text(xml: str, name: str) -> str | None:
    """An ascii UInt8 field-data array of UTF-8 bytes (the layout before String arrays)."""
    m = re.search(rf'<Array type="UInt8" Name="{name}"[^>]*format="ascii">(.*?)</Array>', xml, re.S)
    return bytes(int(v) for v in m.group(1).split()).decode("utf-8") if m else None


def _decode(buf: bytes) -> list[str]:
    return [s.decode("utf-8") for s in buf.split(b"\0")[:-1]]


def _arrays(path: Path):
    """({name: array}, {name: [str]} of field strings, xml header) of a ``.vtu`` in our
    layout, or None for any other .vtu."""
    raw = path.read_bytes()
    start = raw.find(b'<AppendedData encoding="raw">')
    if not raw.startswith(b"<?xml") and not raw.startswith(b"<VTKFile"):
        raise InputError(f"expected a VTK XML file at '{path}', found {raw[:20]!r}")
    if start < 0 or b'header_type="UInt64"' not in raw[:start]:
        return None
    data_start = raw.index(b"_", start) + 1
    xml = raw[:start].decode("utf-8", errors="replace")
    zl = "vtkZLibDataCompressor" in xml
    arrays, strings = {}, {}
    for m in _ARRAY.finditer(xml):
        vtk_type, name, tuples, ncomp, off = m.group(1), m.group(2), m.group(3), int(m.group(4) or 1), int(m.group(5))
        if vtk_type not in _NP_TYPES:
            return None
        pos = data_start + off
        try:
            if zl:
                nb = int(np.frombuffer(raw, "<u8", 1, pos)[0])
                hdr = np.frombuffer(raw, "<u8", 3 + nb, pos)
                pos += 8 * (3 + nb)
                parts = []
                for size in hdr[3:]:
                    parts.append(zlib.decompress(raw[pos : pos + int(size)]))
                    pos += int(size)
                buf = b"".join(parts)
            else:
                nbytes = int(np.frombuffer(raw, "<u8", 1, pos)[0])
                buf = raw[pos + 8 : pos + 8 + nbytes]
            if vtk_type == "String":
                if tuples is not None:  # (field data: names and texts; cell strings are not needed back)
                    strings[name] = _decode(buf)
                continue
            a = np.frombuffer(buf, dtype=_NP_TYPES[vtk_type])
        except (ValueError, zlib.error, UnicodeDecodeError) as exc:
            raise InputError(f"expected a complete .vtu at '{path}', found truncated or corrupt data in '{name}' ({exc})") from None
        arrays[name] = a.reshape(-1, ncomp) if ncomp > 1 else a
    return arrays, strings, xml


def _parsed(path: Path):
    parsed = _arrays(Path(path))
    if parsed is None:
        raise InputError(f"expected a .vtu written by terramesh at '{path}', found another layout")
    return parsed


def _section_names(xml: str, section: str) -> list[str]:
    m = re.search(rf"<{section}[^>]*>(.*?)</{section}>", xml, re.S)
    return re.findall(r'<DataArray type="\w+" Name="([^"]+)"', m.group(1)) if m else []


_OWN = {"material", "boundary_tag", "bulk_node_ids"}


def read_fields(path: Path) -> tuple[dict, dict]:
    """The extra point and tet fields of a ``.vtu`` written by :func:`write`:
    ({name: (n_points, k)}, {name: (n_tets, k)}), terramesh's own arrays excluded."""
    arrays, _, xml = _parsed(path)
    return _fields(arrays, xml)


def _fields(arrays: dict, xml: str) -> tuple[dict, dict]:
    point = {n: arrays[n] for n in _section_names(xml, "PointData") if n not in _OWN}
    cell = {n: arrays[n] for n in _section_names(xml, "CellData") if n not in _OWN}
    return point, cell


def read_face_fields(path: Path) -> dict:
    """The extra face fields ({name: (n_faces, k)}) in the companion of ``path``."""
    companion = faces_path(path)
    if not companion.is_file():
        return {}
    arrays, _, xml = _parsed(companion)
    return {n: arrays[n] for n in _section_names(xml, "CellData") if n not in _OWN}


def _meta_text(strings: dict, xml: str) -> str | None:
    return strings["terramesh"][0] if strings.get("terramesh") else _text(xml, "terramesh")


def read(path: Path) -> TetMesh:
    """Read a ``.vtu`` written by :func:`write` (appended raw or zlib) with its companion
    faces file; any other .vtu via meshio."""
    path = Path(path)
    parsed = _arrays(path)
    if parsed is None:
        from terramesh.export.meshio_io import read as read_other

        return read_other(path)
    return _mesh(path, *parsed)


def read_with_fields(path: Path) -> tuple[TetMesh, dict, dict]:
    """:func:`read` and :func:`read_fields` of a ``.vtu`` written by :func:`write`, the file
    read and parsed once (a partitioned mesh's pieces: each is read whole)."""
    path = Path(path)
    arrays, strings, xml = _parsed(path)
    return _mesh(path, arrays, strings, xml), *_fields(arrays, xml)


def _mesh(path: Path, arrays: dict, strings: dict, xml: str) -> TetMesh:
    """The TetMesh of a parsed ``.vtu`` of our layout (:func:`_arrays`)."""
    need = {"Points", "connectivity", "offsets", "types"}
    if not need <= arrays.keys():
        raise InputError(f"expected arrays {sorted(need)} in '{path}', found {sorted(arrays)}")
    types, conn = arrays["types"], arrays["connectivity"]
    tet, tri = types == VTK_TETRA, types == VTK_TRIANGLE
    if not np.all(tet | tri):
        raise InputError(f"expected only tets and triangles in '{path}', found VTK types {sorted(set(types.tolist()))}")
    nt = int(tet.sum())
    if not np.all(tet[:nt]):
        raise InputError(f"expected tets before faces in '{path}'")
    if len(conn) != 4 * nt + 3 * (len(types) - nt):
        raise InputError(f"expected {4 * nt + 3 * (len(types) - nt):,} connectivity entries in '{path}', found {len(conn):,}")
    points = arrays["Points"]
    tets = conn[: 4 * nt].reshape(-1, 4)
    mats = arrays.get("material", np.ones(len(types), np.int32))[:nt]
    faces = conn[4 * nt :].reshape(-1, 3)  # (the one-file layout; empty in the two-file one)
    tags = arrays.get("boundary_tag", np.zeros(len(types), np.int32))[nt:]
    if strings.get("faces_file"):
        faces, tags = read_companion(path, path.parent / strings["faces_file"][0], points)
    return TetMesh(points, tets, mats, faces, tags, **parse_meta(_meta_text(strings, xml)))


def read_companion(volume: Path, path: Path, points: np.ndarray):
    """(faces in the volume's node numbers, tags) from a companion faces file, checked to be
    the faces of this volume (its nodes are the volume's nodes, at the same places)."""
    if not path.is_file():
        raise InputError(f"expected the faces file '{path.name}' next to '{volume.name}' (its boundary and fault tags), found none")
    parsed = _arrays(path)
    if parsed is None:
        raise InputError(f"expected the faces file '{path}' written by terramesh, found another layout")
    arrays, _, _ = parsed
    need = {"Points", "connectivity", "types", "bulk_node_ids", "boundary_tag"}
    if not need <= arrays.keys() or np.any(arrays["types"] != VTK_TRIANGLE):
        raise InputError(f"expected triangles with {sorted(need)} in '{path}', found {sorted(arrays)}")
    bulk = arrays["bulk_node_ids"].ravel()
    tri = arrays["connectivity"]
    if len(tri) != 3 * len(arrays["types"]) or (len(tri) and (tri.min() < 0 or tri.max() >= len(bulk))):
        raise InputError(f"expected {3 * len(arrays['types']):,} node indices below {len(bulk):,} in '{path}', found others")
    if len(bulk) and (bulk.min() < 0 or bulk.max() >= len(points) or not np.array_equal(points[bulk], arrays["Points"])):
        raise InputError(f"expected the faces in '{path.name}' to lie on the nodes of '{volume.name}', found another mesh's faces")
    return bulk[tri.reshape(-1, 3)], arrays["boundary_tag"]
