"""OpenGeoSys input: the bulk mesh and one boundary mesh per tag (``export --ogs``).

OGS reads a bulk ``.vtu`` of tets whose cell array ``MaterialIDs`` (Int32) selects each
element's medium, and, for every boundary condition or source term, a boundary ``.vtu`` of
triangles that says where each of its parts lies in the bulk mesh: ``bulk_node_ids`` (point
data), ``bulk_element_ids`` and ``bulk_face_ids`` (cell data: the bulk tet holding the face and
the face's local number in OGS's tet rule: 0 = nodes 0-2-1, 1 = 0-1-3, 2 = 1-2-3, 3 = 2-0-3),
all UInt64 as OGS 6.4+ writes them. Files: ``OUT.vtu`` and ``OUT_<tag>.vtu`` for each tag (top,
bottom, west, ..., horizon_<layer>, fault_<name>), written with meshio (small, one-off files:
the bulk mesh is ours to stream in :mod:`.vtu` only where it matters, and OGS needs it without
the boundary triangles).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terramesh.export._atomic import atomic
from terramesh.records import TetMesh

#: OGS's local faces of a tet (MeshLib TetRule4), node triples.
OGS_TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])


def outputs(mesh: TetMesh, path: Path) -> list[Path]:
    """The files :func:`write` makes for ``path``: the bulk mesh, then one per tag."""
    path = Path(path)
    return [path] + [path.with_name(f"{path.stem}_{mesh.tag_names.get(int(t), f'tag_{t}')}.vtu") for t in np.unique(mesh.face_tags)]


def write(mesh: TetMesh, path: Path, *, overwrite: bool = False) -> list[Path]:
    """Write the OGS bulk mesh and its boundary meshes (inside the caller's transaction: all
    of them, or none)."""
    import meshio

    from terramesh.check.topology import face_owners

    files = outputs(mesh, path)
    with atomic(files[0], overwrite) as tmp:
        bulk = meshio.Mesh(
            np.asarray(mesh.points), [("tetra", np.asarray(mesh.tets))], cell_data={"MaterialIDs": [mesh.materials.astype(np.int32)]}
        )
        meshio.write(tmp, bulk, file_format="vtu")
    owner, local = face_owners(mesh.tets, mesh.boundary_faces, local=OGS_TET_FACES)
    for t, out in zip(np.unique(mesh.face_tags), files[1:], strict=True):
        sel = np.flatnonzero(mesh.face_tags == t)
        # Each face as the bulk element's own face (its node order), so a solver integrating
        # over it sees the bulk element's orientation.
        faces = np.take_along_axis(mesh.tets[owner[sel]], OGS_TET_FACES[local[sel]], axis=1)
        nodes, inverse = np.unique(faces, return_inverse=True)
        part = meshio.Mesh(
            np.asarray(mesh.points)[nodes],
            [("triangle", inverse.reshape(-1, 3))],
            point_data={"bulk_node_ids": nodes.astype(np.uint64)},
            cell_data={"bulk_element_ids": [owner[sel].astype(np.uint64)], "bulk_face_ids": [local[sel].astype(np.uint64)]},
        )
        with atomic(out, overwrite) as tmp:
            meshio.write(tmp, part, file_format="vtu")
    return files
