"""XDMF 3 + HDF5 as FEniCSx reads it: a grid of tets with their materials and a grid of the
tagged triangles, on the same geometry.

Heavy data goes to ``<name>.h5`` (``/points``, ``/tets``, ``/faces``, ``/material``,
``/boundary_tag``); the ``.xdmf`` XML references it and carries, in one ``<Information>``
element, the tag and material names, and the CRS and provenance as attributes. Readers:
dolfinx (``XDMFFile.read_mesh(name="mesh")``, ``read_meshtags(mesh, name="mesh")`` for the
materials, ``read_meshtags(mesh, name="facets")`` for the tags) and terramesh (ParaView's
XDMF reader not tried here). meshio reads one grid only: it reads the ``.vtu``.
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

#: The two grids: the tets with their materials (what dolfinx's ``read_mesh`` and
#: ``read_meshtags`` read as the mesh and its cell tags) and the tagged triangles (its facet
#: tags, read with ``read_meshtags`` after the facet-cell connectivity is made).
MESH_GRID, FACET_GRID = "mesh", "facets"


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False) -> list[Path]:
    """Write ``path`` (.xdmf) and ``path.with_suffix('.h5')``, both atomically."""
    import h5py

    h5path = path.with_suffix(".h5")
    nt, nf, n = len(mesh.tets), len(mesh.boundary_faces), len(mesh.points)
    h5name = h5path.name

    def item(ds, dims, nt_="Int", prec=4):
        return f'<DataItem Dimensions="{dims}" NumberType="{nt_}" Precision="{prec}" Format="HDF">{escape(h5name)}:/{ds}</DataItem>'

    # One <Information>: its text is the name map ({name: [id, dim]}, as meshio writes field
    # data), its attributes carry the CRS and the JSON provenance.
    names = "".join(f'<map key={quoteattr(v)} dim="2">{k}</map>' for k, v in sorted(mesh.tag_names.items()))
    names += "".join(f'<map key={quoteattr(v)} dim="3">{k}</map>' for k, v in sorted(mesh.material_names.items()))
    info = (
        f'      <Information Name="terramesh" Value={quoteattr(meta_json(mesh))} '
        f"crs_wkt={quoteattr(crs_wkt(mesh))}><![CDATA[<main>{names}</main>]]></Information>\n"
    )
    geometry = f'      <Geometry GeometryType="XYZ">{item("points", f"{n} 3", "Float", 8)}</Geometry>\n'
    xml = (
        '<?xml version="1.0"?>\n<Xdmf Version="3.0">\n  <Domain>\n'
        f'    <Grid Name="{MESH_GRID}" GridType="Uniform">\n'
        + info
        + f'      <Topology TopologyType="Tetrahedron" NumberOfElements="{nt}" NodesPerElement="4">'
        + f"{item('tets', f'{nt} 4', 'Int', 8)}</Topology>\n"
        + geometry
        + f'      <Attribute Name="material" AttributeType="Scalar" Center="Cell">{item("material", nt)}</Attribute>\n'
        "    </Grid>\n"
        f'    <Grid Name="{FACET_GRID}" GridType="Uniform">\n'
        f'      <Topology TopologyType="Triangle" NumberOfElements="{nf}" NodesPerElement="3">'
        f"{item('faces', f'{nf} 3', 'Int', 8)}</Topology>\n"
        + geometry
        + f'      <Attribute Name="boundary_tag" AttributeType="Scalar" Center="Cell">{item("boundary_tag", nf)}</Attribute>\n'
        "    </Grid>\n  </Domain>\n</Xdmf>\n"
    )
    xdmf_in_place = False
    try:
        with atomic(h5path, overwrite) as tmp_h5:
            with h5py.File(tmp_h5, "w") as h:
                h["points"] = mesh.points
                h["tets"] = mesh.tets.astype(np.int64)
                h["faces"] = mesh.boundary_faces.astype(np.int64)
                h["material"] = mesh.materials.astype(np.int32)
                h["boundary_tag"] = mesh.face_tags.astype(np.int32)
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
    """Read an ``.xdmf`` written by :func:`write` (its two grids, from the ``.h5`` it names);
    an older single-grid mixed file, or another tool's, through meshio."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"expected XDMF XML at '{path}', found a corrupt file ({exc})") from None
    info = {e.get("Name"): e.get("Value") for e in root.iter("Information")}
    grids = {g.get("Name"): g for g in root.iter("Grid")}
    if MESH_GRID not in grids or FACET_GRID not in grids:
        return _read_meshio(path, info)
    import h5py

    h5 = path.with_name(grids[MESH_GRID].find("Geometry/DataItem").text.strip().split(":")[0])
    try:
        with h5py.File(h5, "r") as h:
            arrays = {k: np.asarray(h[k]) for k in ("points", "tets", "faces", "material", "boundary_tag")}
    except (OSError, KeyError) as exc:
        raise InputError(f"expected the HDF5 data of '{path}' in '{h5}', found ({exc})") from None
    from terramesh.export._meta import parse_meta

    return TetMesh(
        arrays["points"].astype(np.float64),
        arrays["tets"],
        arrays["material"],
        arrays["faces"],
        arrays["boundary_tag"],
        **parse_meta(info.get("terramesh")),
    )


def _read_meshio(path: Path, info: dict) -> TetMesh:
    import meshio

    try:
        m = meshio.read(path)
    except (Exception, SystemExit) as exc:  # meshio exits on some read errors
        raise InputError(f"expected a readable XDMF/HDF5 pair at '{path}', found ({exc})") from None
    from terramesh.export._meta import from_meshio

    return from_meshio(m, path, "boundary_tag", "material", info.get("terramesh"))
