"""VTK XML unstructured grid (``.vtu``), written by hand for speed.

Layout: one piece holding the tets (VTK type 10) followed by the tagged boundary faces
(type 5); cell data ``material`` (0 on faces) and ``boundary_tag`` (0 on tets); field data
``crs_wkt``, ``tag_names``, ``material_names`` and ``terramesh`` (JSON provenance) as UTF-8
bytes in UInt8 arrays (readable by VTK and meshio alike), and every name once more as a
one-value Int32 array *named* by it — ``material:<name>`` holding the material id,
``tag:<name>`` the boundary tag id — which ParaView lists by name (Information panel,
spreadsheet's field data) where the JSON shows as numbers. (A VTK ``String`` array would
show the names too, but meshio refuses every file holding one.) Binary data is appended after the XML, raw (default; the arrays are written
straight from memory, no copies) or zlib-compressed in 1 MiB blocks (compressed on two
threads: zlib releases the GIL). meshio's writer builds a full copy of every array and its
compressed mode is single-threaded, which is why this format is ours (DESIGN.md).
"""

from __future__ import annotations

import json
import re
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from terramesh.errors import InputError
from terramesh.export._atomic import atomic
from terramesh.export._meta import crs_wkt, meta_json, parse_meta
from terramesh.records import TetMesh

VTK_TETRA, VTK_TRIANGLE = 10, 5
_BLOCK = 1 << 20
_VTK_TYPES = {
    np.dtype(np.float64): "Float64",
    np.dtype(np.float32): "Float32",
    np.dtype(np.int32): "Int32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.uint8): "UInt8",
}
_NP_TYPES = {v: k for k, v in _VTK_TYPES.items()}


def _string_array(name: str, text: str) -> str:
    """A text as a UInt8 field-data array of its UTF-8 bytes.

    VTK's own ``String`` arrays would be nicer in ParaView, but meshio cannot read them;
    bytes are read by both (``bytes(array).decode()``).
    """
    data = text.encode("utf-8")
    codes = " ".join(str(b) for b in data) if data else ""
    return (
        f'      <Array type="UInt8" Name={quoteattr(name)} NumberOfTuples="{len(data)}" format="ascii">\n        {codes}\n      </Array>\n'
    )


def _name_arrays(mesh: TetMesh) -> str:
    """Each material and tag name as a one-value Int32 field-data array named by it (its id)."""
    items = [(f"material:{v}", k) for k, v in sorted(mesh.material_names.items())]
    items += [(f"tag:{v}", k) for k, v in sorted(mesh.tag_names.items())]
    return "".join(
        f'      <Array type="Int32" Name={quoteattr(name)} NumberOfTuples="1" format="ascii">\n        {int(i)}\n      </Array>\n'
        for name, i in items
    )


class _Array:
    """An appended array given as a list of contiguous chunks (written without concatenation)."""

    def __init__(self, name, dtype, ncomp, chunks, nbytes):
        self.name, self.dtype, self.ncomp, self.chunks, self.nbytes = name, np.dtype(dtype), ncomp, chunks, nbytes


def _chunked(arrays):
    """Split arrays into contiguous flat chunks of at most _BLOCK bytes each (views, no copies)."""
    for a in arrays:
        flat = np.ascontiguousarray(a).reshape(-1)
        step = max(1, _BLOCK // max(flat.itemsize, 1))
        for lo in range(0, len(flat), step):
            yield flat[lo : lo + step]


def _offsets(n_tets: int, n_faces: int, dtype):
    """Offsets array, generated chunk by chunk (4, 8, ..., 4T, 4T + 3, ...)."""
    step = _BLOCK // np.dtype(dtype).itemsize
    for lo in range(0, n_tets, step):
        yield (np.arange(lo + 1, min(lo + step, n_tets) + 1, dtype=dtype) * 4)
    base = 4 * n_tets
    for lo in range(0, n_faces, step):
        yield (base + np.arange(lo + 1, min(lo + step, n_faces) + 1, dtype=dtype) * 3)


def _const(value, count: int, dtype):
    step = _BLOCK // np.dtype(dtype).itemsize
    for lo in range(0, count, step):
        yield np.full(min(step, count - lo), value, dtype=dtype)


def _field(name, values, rows: int, pad_to: int | None = None):
    """An extra data array: ``values`` (rows, k) or (rows,), padded with NaN to ``pad_to``."""
    v = np.asarray(values)
    if v.ndim == 1:
        v = v[:, None]
    if len(v) != rows and not (pad_to is not None and len(v) == pad_to):
        raise InputError(f"expected {rows} rows for field '{name}', found {len(v)}")
    if pad_to is not None and len(v) == rows and pad_to > rows:
        v = np.vstack([v.astype(np.float64), np.full((pad_to - rows, v.shape[1]), np.nan)])
    if v.dtype not in _VTK_TYPES:
        v = v.astype(np.float64)
    v = np.ascontiguousarray(v)
    return _Array(name, v.dtype, v.shape[1], lambda v=v: _chunked([v]), v.nbytes)


def write(
    mesh: TetMesh,
    path: Path,
    *,
    overwrite: bool = False,
    compression: str | None = None,
    level: int = 1,
    point_data: dict | None = None,
    cell_data: dict | None = None,
) -> list[Path]:
    """Write ``.vtu``.

    Parameters
    ----------
    compression : None or "zlib"
        None (default): raw appended binary, fastest. ``"zlib"``: VTK zlib blocks.
    level : int
        zlib level (1 = fastest).
    point_data : dict, optional
        ``{name: (n_points, k) array}`` extra nodal fields.
    cell_data : dict, optional
        ``{name: array}`` extra cell fields, (n_tets, k) (NaN on the boundary faces) or
        (n_tets + n_faces, k) (tets first, then the faces in ``mesh.boundary_faces`` order).
        Six-component fields are symmetric tensors in ParaView's order XX, YY, ZZ, XY, YZ, XZ.
    """
    if compression not in (None, "none", "raw", "zlib"):
        raise InputError(f"expected vtu compression 'raw' or 'zlib', found {compression!r}")
    zl = compression == "zlib"
    T, F = mesh.tets, mesh.boundary_faces
    nt, nf = len(T), len(F)
    idt = np.dtype(np.int64) if (4 * nt + 3 * nf) >= np.iinfo(np.int32).max else np.dtype(T.dtype)
    conn_parts = [T.astype(idt, copy=False), F.astype(idt, copy=False)]
    arrays = [
        _Array("Points", np.float64, 3, lambda: _chunked([mesh.points]), mesh.points.nbytes),
        _Array("connectivity", idt, 1, lambda: _chunked(conn_parts), (4 * nt + 3 * nf) * idt.itemsize),
        _Array("offsets", idt, 1, lambda: _offsets(nt, nf, idt), (nt + nf) * idt.itemsize),
        _Array(
            "types",
            np.uint8,
            1,
            lambda: (c for g in (_const(VTK_TETRA, nt, np.uint8), _const(VTK_TRIANGLE, nf, np.uint8)) for c in g),
            nt + nf,
        ),
        _Array(
            "material", np.int32, 1, lambda: (c for g in (_chunked([mesh.materials]), _const(0, nf, np.int32)) for c in g), 4 * (nt + nf)
        ),
        _Array(
            "boundary_tag",
            np.int32,
            1,
            lambda: (c for g in (_const(0, nt, np.int32), _chunked([mesh.face_tags])) for c in g),
            4 * (nt + nf),
        ),
    ]
    pdata = [_field(k, v, len(mesh.points)) for k, v in (point_data or {}).items()]
    cdata = [_field(k, v, nt, nt + nf) for k, v in (cell_data or {}).items()]
    arrays += pdata + cdata
    # Offsets within the appended block need each array's stored size: for zlib that is only
    # known after compressing, so compressed arrays are produced first and kept.
    encoded = {}
    if zl:
        with ThreadPoolExecutor(max_workers=2) as pool:
            for arr in arrays:
                blocks = list(
                    pool.map(lambda c: zlib.compress(memoryview(np.ascontiguousarray(c)).cast("B"), level), _rechunk(arr.chunks(), _BLOCK))
                )
                encoded[arr.name] = blocks
    offset = 0
    offsets = {}
    for arr in arrays:
        offsets[arr.name] = offset
        if zl:
            blocks = encoded[arr.name]
            offset += 8 * (3 + len(blocks)) + sum(len(b) for b in blocks)
        else:
            offset += 8 + arr.nbytes

    def da(arr):
        return (
            f'<DataArray type="{_VTK_TYPES[arr.dtype]}" Name="{arr.name}"'
            + (f' NumberOfComponents="{arr.ncomp}"' if arr.ncomp > 1 else "")
            + f' format="appended" offset="{offsets[arr.name]}"/>'
        )

    crs = crs_wkt(mesh)
    header = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64"'
        + (' compressor="vtkZLibDataCompressor"' if zl else "")
        + ">\n"
        "  <UnstructuredGrid>\n    <FieldData>\n"
        + _string_array("crs_wkt", crs)
        + _string_array("tag_names", json.dumps(mesh.tag_names, sort_keys=True))
        + _string_array("material_names", json.dumps(mesh.material_names, sort_keys=True))
        + _string_array("terramesh", meta_json(mesh))
        + _name_arrays(mesh)
        + "    </FieldData>\n"
        f'    <Piece NumberOfPoints="{len(mesh.points)}" NumberOfCells="{nt + nf}">\n'
        + ("      <PointData>\n" + "".join(f"        {da(a)}\n" for a in pdata) + "      </PointData>\n" if pdata else "")
        + f"      <Points>\n        {da(arrays[0])}\n      </Points>\n"
        f"      <Cells>\n        {da(arrays[1])}\n        {da(arrays[2])}\n        {da(arrays[3])}\n      </Cells>\n"
        + f'      <CellData Scalars="material">\n        {da(arrays[4])}\n        {da(arrays[5])}\n'
        + "".join(f"        {da(a)}\n" for a in cdata)
        + "      </CellData>\n"
        "    </Piece>\n  </UnstructuredGrid>\n"
        '  <AppendedData encoding="raw">\n   _'
    )
    with atomic(path, overwrite) as tmp:
        with open(tmp, "wb", buffering=0) as f:
            f.write(header.encode("utf-8"))
            for arr in arrays:
                if zl:
                    blocks = encoded[arr.name]
                    last = arr.nbytes - _BLOCK * (len(blocks) - 1) if blocks else 0
                    f.write(np.array([len(blocks), _BLOCK, last] + [len(b) for b in blocks], dtype="<u8").tobytes())
                    for b in blocks:
                        f.write(b)
                else:
                    f.write(np.uint64(arr.nbytes).tobytes())
                    for c in arr.chunks():
                        f.write(memoryview(np.ascontiguousarray(c)).cast("B"))
            f.write(b"\n  </AppendedData>\n</VTKFile>\n")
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


def _text(xml: str, name: str) -> str | None:
    """A UInt8 field-data array (see :func:`_string_array`) decoded back to text."""
    m = re.search(rf'<Array type="UInt8" Name="{name}"[^>]*format="ascii">(.*?)</Array>', xml, re.S)
    return bytes(int(v) for v in m.group(1).split()).decode("utf-8") if m else None


def _arrays(path: Path):
    """({name: array}, xml header) of a ``.vtu`` in our layout, or None for any other .vtu."""
    raw = path.read_bytes()
    start = raw.find(b'<AppendedData encoding="raw">')
    if not raw.startswith(b"<?xml") and not raw.startswith(b"<VTKFile"):
        raise InputError(f"expected a VTK XML file at '{path}', found {raw[:20]!r}")
    if start < 0 or b'header_type="UInt64"' not in raw[:start]:
        return None
    data_start = raw.index(b"_", start) + 1
    xml = raw[:start].decode("utf-8", errors="replace")
    zl = "vtkZLibDataCompressor" in xml
    arrays = {}
    for m in re.finditer(r'<DataArray type="(\w+)" Name="(\w+)"(?: NumberOfComponents="(\d+)")? format="appended" offset="(\d+)"/>', xml):
        dtype, name, ncomp, off = _NP_TYPES[m.group(1)], m.group(2), int(m.group(3) or 1), int(m.group(4))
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
            a = np.frombuffer(buf, dtype=dtype)
        except (ValueError, zlib.error) as exc:
            raise InputError(f"expected a complete .vtu at '{path}', found truncated or corrupt data in '{name}' ({exc})") from None
        arrays[name] = a.reshape(-1, ncomp) if ncomp > 1 else a
    return arrays, xml


def read_fields(path: Path) -> tuple[dict, dict]:
    """The extra point and cell fields of a ``.vtu`` written by :func:`write`:
    ({name: (n_points, k)}, {name: (n_tets + n_faces, k)}), ``material``/``boundary_tag`` excluded."""
    parsed = _arrays(Path(path))
    if parsed is None:
        raise InputError(f"expected a .vtu written by terramesh at '{path}', found another layout")
    arrays, xml = parsed

    def names(section):
        m = re.search(rf"<{section}[^>]*>(.*?)</{section}>", xml, re.S)
        return re.findall(r'Name="(\w+)"', m.group(1)) if m else []

    point = {n: arrays[n] for n in names("PointData")}
    cell = {n: arrays[n] for n in names("CellData") if n not in ("material", "boundary_tag")}
    return point, cell


def read(path: Path) -> TetMesh:
    """Read a ``.vtu`` written by :func:`write` (appended raw or zlib); others via meshio."""
    parsed = _arrays(path)
    if parsed is None:
        from terramesh.export.meshio_io import read as read_other

        return read_other(path)
    arrays, xml = parsed
    need = {"Points", "connectivity", "offsets", "types"}
    if not need <= arrays.keys():
        raise InputError(f"expected arrays {sorted(need)} in '{path}', found {sorted(arrays)}")
    types = arrays["types"]
    conn = arrays["connectivity"]
    tet = types == VTK_TETRA
    tri = types == VTK_TRIANGLE
    if not np.all(tet | tri):
        raise InputError(f"expected only tets and triangles in '{path}', found VTK types {sorted(set(types.tolist()))}")
    nt = int(tet.sum())
    if not np.all(tet[:nt]):
        raise InputError(f"expected tets before faces in '{path}'")
    tets = conn[: 4 * nt].reshape(-1, 4)
    faces = conn[4 * nt :].reshape(-1, 3)
    mats = arrays.get("material", np.ones(len(types), np.int32))[:nt]
    tags = arrays.get("boundary_tag", np.zeros(len(types), np.int32))[nt:]
    meta_text = _text(xml, "terramesh")
    return TetMesh(arrays["Points"], tets, mats, faces, tags, **parse_meta(meta_text))
