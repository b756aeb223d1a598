"""XDMF 3 + HDF5: one grid with mixed topology (tets then tagged triangles).

Heavy data goes to ``<name>.h5`` (``/points``, ``/topology``, ``/material``,
``/boundary_tag``); the ``.xdmf`` XML references it and carries, in one ``<Information>``
element, the tag and material names in the form meshio reads as field data, and the CRS and
provenance as attributes. Readers: ParaView/VTK, meshio.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from terramesh.errors import InputError
from terramesh.export._atomic import atomic
from terramesh.export._meta import crs_wkt, meta_json
from terramesh.records import TetMesh

XDMF_TET, XDMF_TRI = 6, 4


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False) -> list[Path]:
    """Write ``path`` (.xdmf) and ``path.with_suffix('.h5')``, both atomically."""
    import h5py

    h5path = path.with_suffix(".h5")
    T, F = mesh.tets, mesh.boundary_faces
    nt, nf = len(T), len(F)
    topo = np.empty(5 * nt + 4 * nf, np.int64)
    topo[: 5 * nt].reshape(nt, 5)[:, 0] = XDMF_TET
    topo[: 5 * nt].reshape(nt, 5)[:, 1:] = T
    topo[5 * nt :].reshape(nf, 4)[:, 0] = XDMF_TRI
    topo[5 * nt :].reshape(nf, 4)[:, 1:] = F
    mat = np.concatenate([mesh.materials, np.zeros(nf, np.int32)])
    tag = np.concatenate([np.zeros(nt, np.int32), mesh.face_tags])
    n = len(mesh.points)
    h5name = h5path.name

    def item(ds, dims, nt_="Int", prec=4):
        return f'<DataItem Dimensions="{dims}" NumberType="{nt_}" Precision="{prec}" Format="HDF">{escape(h5name)}:/{ds}</DataItem>'

    # One <Information>: its text is the name map meshio reads into field_data
    # ({name: [id, dim]}), its attributes carry the CRS and the JSON provenance.
    names = "".join(f'<map key={quoteattr(v)} dim="2">{k}</map>' for k, v in sorted(mesh.tag_names.items()))
    names += "".join(f'<map key={quoteattr(v)} dim="3">{k}</map>' for k, v in sorted(mesh.material_names.items()))
    info = (
        f'      <Information Name="terramesh" Value={quoteattr(meta_json(mesh))} '
        f"crs_wkt={quoteattr(crs_wkt(mesh))}><![CDATA[<main>{names}</main>]]></Information>\n"
    )
    xml = (
        '<?xml version="1.0"?>\n<Xdmf Version="3.0">\n  <Domain>\n'
        + '    <Grid Name="terramesh" GridType="Uniform">\n'
        + info
        + f'      <Topology TopologyType="Mixed" NumberOfElements="{nt + nf}">{item("topology", len(topo), "Int", 8)}</Topology>\n'
        f'      <Geometry GeometryType="XYZ">{item("points", f"{n} 3", "Float", 8)}</Geometry>\n'
        f'      <Attribute Name="material" AttributeType="Scalar" Center="Cell">{item("material", nt + nf)}</Attribute>\n'
        f'      <Attribute Name="boundary_tag" AttributeType="Scalar" Center="Cell">{item("boundary_tag", nt + nf)}</Attribute>\n'
        "    </Grid>\n  </Domain>\n</Xdmf>\n"
    )
    xdmf_in_place = False
    try:
        with atomic(h5path, overwrite) as tmp_h5:
            with h5py.File(tmp_h5, "w") as h:
                h["points"] = mesh.points
                h["topology"] = topo
                h["material"] = mat
                h["boundary_tag"] = tag
            with atomic(path, overwrite) as tmp_x:
                tmp_x.write_text(xml, encoding="utf-8")
            xdmf_in_place = True
            # The .h5 is renamed on leaving this block.
    except BaseException:
        # The .xdmf was renamed but the .h5 was not (a failed rename, Ctrl-C between the
        # two): remove the .xdmf too, so no half pair is left.
        if xdmf_in_place:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        raise
    return [path, h5path]


def read(path: Path) -> TetMesh:
    """Read an ``.xdmf`` written by :func:`write` (geometry and tags through meshio)."""
    import xml.etree.ElementTree as ET

    import meshio

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"expected XDMF XML at '{path}', found a corrupt file ({exc})") from None
    info = {e.get("Name"): e.get("Value") for e in root.iter("Information")}
    try:
        m = meshio.read(path)
    except (Exception, SystemExit) as exc:  # meshio exits on some read errors
        raise InputError(f"expected a readable XDMF/HDF5 pair at '{path}', found ({exc})") from None
    from terramesh.export._meta import from_meshio

    return from_meshio(m, path, "boundary_tag", "material", info.get("terramesh"))
