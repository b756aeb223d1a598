"""Each solver's own reader on terramesh's files (issue 15): PETSc's DMPlex gmsh reader (the
one PyLith uses), under the system Python where Debian's python3-petsc4py lives."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

import terramesh as tm

PETSC_DIR = Path("/usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real")
SYSTEM_PYTHON = Path("/usr/bin/python3")

#: Reads a .msh with DMPlex and prints the sizes of its label strata as JSON.
DMPLEX = """
import json, sys, petsc4py
petsc4py.init(sys.argv[2:])
from petsc4py import PETSc
dm = PETSc.DMPlex().createFromFile(sys.argv[1], interpolate=True)
out = {"dim": dm.getDimension(), "cells": dm.getHeightStratum(0)[1] - dm.getHeightStratum(0)[0]}
depth = dm.getLabel("depth")
for i in range(dm.getNumLabels()):
    name = dm.getLabelName(i)
    if name in ("depth", "celltype"):
        continue
    lab = dm.getLabel(name)
    out[name] = {}
    for v in lab.getValueIS().getIndices():
        pts = lab.getStratumIS(int(v)).getIndices()
        by_depth = [0, 0, 0, 0]
        for p_ in pts:
            by_depth[depth.getValue(int(p_))] += 1
        out[name][int(v)] = by_depth  # points of the stratum at depth 0 (vertices) .. 3 (cells)
print(json.dumps(out))
"""
#: The options PyLith sets for a Gmsh mesh: a label per physical group name, and the
#: vertices of every labelled element marked too (its fault edges are vertex groups).
PYLITH_OPTIONS = ("-dm_plex_gmsh_use_regions", "-dm_plex_gmsh_mark_vertices")


def _petsc_ok() -> bool:
    if not SYSTEM_PYTHON.is_file() or not PETSC_DIR.is_dir():
        return False
    env = {"PETSC_DIR": str(PETSC_DIR), "PATH": "/usr/bin:/bin"}
    return subprocess.run([str(SYSTEM_PYTHON), "-c", "import petsc4py"], env=env, capture_output=True).returncode == 0


needs_petsc = pytest.mark.skipif(not _petsc_ok(), reason="PETSc's python3-petsc4py not installed (apt-get install python3-petsc4py)")


def dmplex_sets(path: Path, *options: str) -> dict:
    """{label name: {value: stratum size}} of the DMPlex PETSc reads from ``path`` (and the
    dimension and cell count)."""
    env = {"PETSC_DIR": str(PETSC_DIR), "PATH": "/usr/bin:/bin"}
    run = subprocess.run([str(SYSTEM_PYTHON), "-c", DMPLEX, str(path), *options], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    return {k: ({int(i): n for i, n in v.items()} if isinstance(v, dict) else v) for k, v in out.items()}


@pytest.fixture
def faulted_layers(tmp_path):
    """A two-layer block (cover over crust) with a fault ending inside it (buried edges)."""
    from affine import Affine
    from conftest import geojson, write_raster

    d, cols, rows = 500.0, 40, 30
    X, Y = np.meshgrid(500_000 + d * (np.arange(cols) + 0.5), 4_215_000 - d * (np.arange(rows) + 0.5))
    Z = 1500 + 400 * np.sin(X / 6000.0) * np.cos(Y / 9000.0)
    dem = write_raster(tmp_path / "dem.tif", Z.astype(np.float32), Affine(d, 0, 500_000, 0, -d, 4_215_000), "EPSG:32638")
    faults = geojson(tmp_path / "f.geojson", [({"name": "Buried", "average_dip": 60}, [[504_000, 4_205_000], [512_000, 4_207_000]])])
    cfg = tm.MeshConfig(
        dem=str(dem), faults=str(faults), depth=8000.0, fault_size=500.0, background_size=2000.0,
        layer=({"name": "cover", "base": {"depth": 1500.0}}, {"name": "crust"}),
    )  # fmt: skip
    return tm.build_mesh(cfg).mesh


@needs_petsc
def test_petsc_dmplex_reads_materials_boundaries_faults_and_tip_edges(tmp_path, faulted_layers):
    # A layered block with a buried fault: Cell Sets per material, Face Sets per boundary,
    # horizon and fault tag, their sizes those of the mesh; with PyLith's options a label per
    # name, the fault's buried edges a vertex group.
    mesh = faulted_layers
    out = tmp_path / "m.msh"
    tm.write_mesh(mesh, out)
    sets = dmplex_sets(out)
    assert sets["dim"] == 3 and sets["cells"] == mesh.n_tets
    want_cells = {int(m): int(c) for m, c in zip(*np.unique(mesh.materials, return_counts=True), strict=True)}
    assert {m: d[3] for m, d in sets["Cell Sets"].items()} == want_cells and len(want_cells) == 2
    want_faces = {int(t): int(c) for t, c in zip(*np.unique(mesh.face_tags, return_counts=True), strict=True)}
    assert {t: d[2] for t, d in sets["Face Sets"].items()} == want_faces
    names = mesh.tag_names
    assert any(names[t].startswith("fault_") for t in want_faces) and any(names[t].startswith("horizon_") for t in want_faces)
    # As PyLith reads it: a label per name — materials, boundaries, horizon, fault (its faces
    # and their vertices) and the fault's buried edges as the vertex group PyLith's `edge` names.
    from terramesh.check.topology import fault_tip_edges

    named = dmplex_sets(out, *PYLITH_OPTIONS)
    for m, n in want_cells.items():
        assert named[mesh.material_names[m]][m][3] == n
    for t, n in want_faces.items():
        assert named[names[t]][t][2] == n
    tips = fault_tip_edges(mesh)
    assert tips
    for t, e in tips.items():
        assert named[f"{names[t]}_edges"] == {t: [len(np.unique(e)), 0, 0, 0]}
    # Every group the PyLith .cfg names is a label PETSc made, with that value.
    import configparser

    from terramesh.export.msh import pylith_cfg

    cfg = configparser.ConfigParser()
    cfg.read_string(pylith_cfg(mesh, out))
    groups = [(c["label"], c["label_value"]) for k, c in cfg.items() if "label" in c]
    groups += [(c["edge"], c["edge_value"]) for k, c in cfg.items() if "edge" in c]
    assert len(groups) == len(want_cells) + len(want_faces) - 1 + len(tips)  # (the horizon is no group of PyLith's)
    for label, value in groups:
        assert int(value) in named[label], (label, value)
    assert cfg["pylithapp.problem.interfaces.fault_Buried"]["edge"] == "fault_Buried_edges"
    # and terramesh still reads its provenance back from the section after $Elements
    back = tm.read_mesh(out)
    assert back.meta.get("source_sha256") == mesh.meta.get("source_sha256") and back.tag_names == mesh.tag_names


def test_pylith_cfg_names_every_group_of_the_mesh(tmp_path, utm_tif, capsys):
    # `export OUT.msh --pylith`: the reader, PETSc's options, and each material, boundary and
    # fault group by the label name and value the .msh gives them (a layered block here);
    # the .cfg parses as INI (PyLith's cfg syntax) and its labels are the mesh's.
    import configparser

    from terramesh.cli.main import main

    path, *_ = utm_tif
    src = tmp_path / "m.vtu"
    layers = ["--layer", "cover=depth:40", "--layer", "crust"]
    assert main(["mesh", str(path), "-o", str(src), "--depth", "2000", *layers, "-q", "--no-report"]) == 0
    assert main(["export", str(src), str(tmp_path / "m.msh"), "--pylith"]) == 0
    assert "m.pylith.cfg" in capsys.readouterr().out
    cfg = configparser.ConfigParser()
    cfg.read(tmp_path / "m.pylith.cfg")
    mesh = tm.read_mesh(tmp_path / "m.msh")
    assert cfg["pylithapp.mesh_generator"]["reader.filename"] == "m.msh"
    assert cfg["pylithapp.petsc"]["dm_plex_gmsh_use_regions"] == "true"
    assert cfg["pylithapp.problem"]["materials"] == "[cover, crust]"
    for m, name in mesh.material_names.items():
        assert cfg[f"pylithapp.problem.materials.{name}"]["label_value"] == str(m)
    bcs = cfg["pylithapp.problem"]["bc"].strip("[]").split(", ")
    assert set(bcs) == {"top", "bottom", "west", "east", "south", "north"}
    for t, name in mesh.tag_names.items():
        if name in bcs:
            assert cfg[f"pylithapp.problem.bc.{name}"] == {"label": name, "label_value": str(t)} | dict(cfg.defaults())
    assert main(["export", str(src), str(tmp_path / "m.inp"), "--pylith"]) == 2
    assert "--pylith" in capsys.readouterr().err


@pytest.mark.parametrize("degree", [1, 2])
def test_check_and_info_read_terramesh_s_own_calculix_decks(tmp_path, utm_tif, capsys, degree):
    # `terramesh check ea.inp` refused its own deck ("found 'U'": the *NODE PRINT block read as
    # nodes); a C3D10 deck reads as its corner tets, the same mesh as the .vtu it came from.
    from terramesh.cli.main import main

    path, *_ = utm_tif
    src = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "-o", str(src), "--depth", "2000", "-q", "--no-report"]) == 0
    cfg = tmp_path / "fe.toml"
    cfg.write_text(f"degree = {degree}\n")
    deck = tmp_path / "deck.inp"
    assert main(["export", str(src), str(deck), "--calculix", "--config", str(cfg), "-q"]) == 0
    assert ("C3D10" in deck.read_text()) == (degree == 2)
    capsys.readouterr()
    assert main(["check", str(deck)]) == 0 and "VALID" in capsys.readouterr().out
    assert main(["info", str(deck)]) == 0
    a, b = tm.read_mesh(src), tm.read_mesh(deck)
    np.testing.assert_allclose(b.points, a.points, rtol=0, atol=1e-6)
    assert np.array_equal(b.tets, a.tets) and np.array_equal(b.materials, a.materials)
    assert sorted(map(tuple, np.sort(b.boundary_faces, axis=1))) == sorted(map(tuple, np.sort(a.boundary_faces, axis=1)))


def test_exodus_blocks_side_sets_and_node_sets_as_vtk_and_meshio_read_them(tmp_path, faulted_layers):
    # Exodus II through netCDF4: an element block per material, a side set and a node set per
    # tag (the faults' buried edges as node sets too), named; VTK's vtkExodusIIReader reads
    # every block, side set and node set with the right counts, meshio the cells; terramesh
    # reads it back bit-exact (points, tets in their order, materials, faces, names, CRS).
    from vtkmodules.vtkIOExodus import vtkExodusIIReader

    from terramesh.check.topology import fault_tip_edges

    mesh = faulted_layers
    out = tmp_path / "m.exo"
    tm.write_mesh(mesh, out)
    r = vtkExodusIIReader()
    r.SetFileName(str(out))
    r.UpdateInformation()
    blocks = {r.GetObjectName(r.ELEM_BLOCK, i).split(":")[0].strip(): r.GetNumberOfEntriesInObject(r.ELEM_BLOCK, i)
              for i in range(r.GetNumberOfObjects(r.ELEM_BLOCK))}  # fmt: skip
    assert blocks == {mesh.material_names[int(m)]: int(c) for m, c in zip(*np.unique(mesh.materials, return_counts=True), strict=True)}
    sides = {r.GetObjectName(r.SIDE_SET, i).split(":")[0].strip(): r.GetNumberOfEntriesInObject(r.SIDE_SET, i)
             for i in range(r.GetNumberOfObjects(r.SIDE_SET))}  # fmt: skip
    want = {mesh.tag_names[int(t)]: int(c) for t, c in zip(*np.unique(mesh.face_tags, return_counts=True), strict=True)}
    assert sides == want and {"fault_Buried", "horizon_cover", "top"} <= set(sides)
    nodes = {r.GetObjectName(r.NODE_SET, i).split(":")[0].strip(): r.GetNumberOfEntriesInObject(r.NODE_SET, i)
             for i in range(r.GetNumberOfObjects(r.NODE_SET))}  # fmt: skip
    tips = fault_tip_edges(mesh)
    assert tips and nodes["fault_Buried_edges"] == len(np.unique(next(iter(tips.values()))))
    assert nodes["top"] == len(np.unique(mesh.boundary_faces[mesh.face_tags == 1]))
    # VTK's side sets are the faces terramesh wrote (the side numbering agrees): same node triples
    faces = [np.sort(np.sort(mesh.boundary_faces[mesh.face_tags == t], axis=1), axis=0) for t in np.unique(mesh.face_tags)]
    got = _vtk_side_sets(r)
    assert len(got) == len(sides)
    for g in got:  # every side set VTK made is one of the mesh's tags, node for node
        assert any(g.shape == f.shape and np.array_equal(g, f) for f in faces)
    import meshio

    m = meshio.read(out)
    assert sum(len(c.data) for c in m.cells if c.type == "tetra") == mesh.n_tets
    back = tm.read_mesh(out)
    assert np.array_equal(back.points, mesh.points) and np.array_equal(back.tets, mesh.tets)
    assert np.array_equal(back.materials, mesh.materials) and back.tag_names == mesh.tag_names
    a = np.sort(np.column_stack([np.sort(mesh.boundary_faces, axis=1), mesh.face_tags]), axis=0)
    b = np.sort(np.column_stack([np.sort(back.boundary_faces, axis=1), back.face_tags]), axis=0)
    assert np.array_equal(a, b) and back.crs.equals(mesh.crs)
    assert tm.validate(back).valid


def _vtk_side_sets(r) -> list:
    """Each side set VTK's Exodus reader makes, as sorted rows of sorted global node ids."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    r.SetGenerateGlobalNodeIdArray(1)
    for i in range(r.GetNumberOfObjects(r.ELEM_BLOCK)):
        r.SetObjectStatus(r.ELEM_BLOCK, i, 0)
    for i in range(r.GetNumberOfObjects(r.SIDE_SET)):
        r.SetObjectStatus(r.SIDE_SET, i, 1)
    r.Update()
    it = r.GetOutput().NewIterator()
    it.InitTraversal()
    out = []
    while not it.IsDoneWithTraversal():
        grid = it.GetCurrentDataObject()
        ids = vtk_to_numpy(grid.GetPointData().GetArray("GlobalNodeId")) - 1
        cells = vtk_to_numpy(grid.GetCells().GetConnectivityArray()).reshape(-1, 3)
        out.append(np.sort(np.sort(ids[cells], axis=1), axis=0))
        it.GoToNextItem()
    return out


def test_ogs_bulk_and_boundary_meshes_point_into_the_bulk(tmp_path, faulted_layers, capsys):
    # `export OUT.vtu --ogs`: a tets-only bulk mesh with Int32 MaterialIDs and a boundary mesh
    # per tag whose bulk_node_ids / bulk_element_ids / bulk_face_ids (UInt64) name, for every
    # face, the bulk tet and its local face (OGS's tet rule) — read with VTK's own XML reader.
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    from terramesh.cli.main import main
    from terramesh.export.ogs import OGS_TET_FACES

    mesh = faulted_layers
    src = tmp_path / "m.vtu"
    tm.write_mesh(mesh, src)
    assert main(["export", str(src), str(tmp_path / "ogs.vtu"), "--ogs", "-q"]) == 0

    def read(path):
        r = vtkXMLUnstructuredGridReader()
        r.SetFileName(str(path))
        r.Update()
        return r.GetOutput()

    bulk = read(tmp_path / "ogs.vtu")
    cells = vtk_to_numpy(bulk.GetCells().GetConnectivityArray()).reshape(-1, 4)
    mat = bulk.GetCellData().GetArray("MaterialIDs")
    assert mat.GetDataTypeAsString() == "int" and cells.shape == mesh.tets.shape
    assert np.array_equal(vtk_to_numpy(mat), mesh.materials) and np.array_equal(cells, mesh.tets)
    for t, name in mesh.tag_names.items():
        if not np.any(mesh.face_tags == t):
            continue
        part = read(tmp_path / f"ogs_{name}.vtu")
        pd, cd = part.GetPointData(), part.GetCellData()
        assert all(
            a.GetDataTypeAsString().startswith("unsigned long") and a.GetDataTypeSize() == 8
            for a in (pd.GetArray("bulk_node_ids"), cd.GetArray("bulk_element_ids"))
        )
        nodes = vtk_to_numpy(pd.GetArray("bulk_node_ids")).astype(np.int64)
        elem = vtk_to_numpy(cd.GetArray("bulk_element_ids")).astype(np.int64)
        face = vtk_to_numpy(cd.GetArray("bulk_face_ids")).astype(np.int64)
        tri = nodes[vtk_to_numpy(part.GetCells().GetConnectivityArray()).reshape(-1, 3)]
        np.testing.assert_array_equal(tri, np.take_along_axis(cells[elem], OGS_TET_FACES[face], axis=1))  # every face its bulk tet's
        np.testing.assert_allclose(vtk_to_numpy(part.GetPoints().GetData()), mesh.points[nodes])
        want = np.sort(np.sort(mesh.boundary_faces[mesh.face_tags == t], axis=1), axis=0)
        assert np.array_equal(np.sort(np.sort(tri, axis=1), axis=0), want)  # and the tag's faces, all of them
    assert main(["export", str(src), str(tmp_path / "ogs.msh"), "--ogs"]) == 2
    assert "--ogs" in capsys.readouterr().err


DOLFINX_GRAVITY = """
import json, sys
import numpy as np, ufl
from mpi4py import MPI
from petsc4py import PETSc
from dolfinx import fem, geometry, io
from dolfinx.fem.petsc import LinearProblem

path, E, nu, rho, g, x, y, z = sys.argv[1], *map(float, sys.argv[2:])
with io.XDMFFile(MPI.COMM_WORLD, path, "r") as f:
    mesh = f.read_mesh(name="mesh")
    cells = f.read_meshtags(mesh, name="mesh")
    mesh.topology.create_connectivity(2, 3)
    facets = f.read_meshtags(mesh, name="facets")
V = fem.VectorFunctionSpace(mesh, ("CG", 1))
mu, lam = E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))
eps = lambda w: ufl.sym(ufl.grad(w))
sig = lambda w: 2 * mu * eps(w) + lam * ufl.tr(eps(w)) * ufl.Identity(3)
u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
f_ = fem.Constant(mesh, PETSc.ScalarType((0.0, 0.0, -rho * g)))
# terramesh fe's defaults: bottom fixed, the walls on rollers, the top free
bcs = [fem.dirichletbc(PETSc.ScalarType(0), fem.locate_dofs_topological(V.sub(c), 2, facets.find(t)), V.sub(c))
       for t, comps in ((2, (0, 1, 2)), (3, (0,)), (4, (0,)), (5, (1,)), (6, (1,))) for c in comps]
uh = LinearProblem(ufl.inner(sig(u), eps(v)) * ufl.dx, ufl.dot(f_, v) * ufl.dx, bcs=bcs,
                   petsc_options={"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-12}).solve()
W = fem.TensorFunctionSpace(mesh, ("DG", 0))
s = fem.Function(W)
s.interpolate(fem.Expression(sig(uh), W.element.interpolation_points()))
pt = np.array([[x, y, z]])
hit = geometry.compute_colliding_cells(mesh, geometry.compute_collisions(geometry.BoundingBoxTree(mesh, 3), pt), pt)
tags = {int(t): int((facets.values == t).sum()) for t in set(facets.values.tolist())}
print(json.dumps({"sigma_zz": float(s.eval(pt, hit.links(0)[:1])[8]), "cells": int(mesh.topology.index_map(3).size_local),
                  "materials": sorted(set(cells.values.tolist())), "facets": tags}))
"""


def _dolfinx_ok() -> bool:
    return SYSTEM_PYTHON.is_file() and subprocess.run([str(SYSTEM_PYTHON), "-c", "import dolfinx"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _dolfinx_ok(), reason="dolfinx not installed (apt-get install python3-dolfinx)")
def test_dolfinx_reads_the_xdmf_and_its_gravity_solve_agrees_with_terramesh_fe(tmp_path, utm_tif):
    # dolfinx's XDMFFile.read_mesh / read_meshtags read the mesh, its materials (cell tags) and
    # its boundary tags (facet tags); a gravity solve in dolfinx on it reproduces terramesh fe's
    # sigma_zz at mid-depth within 1 %.
    from terramesh.cli.main import main

    path, *_ = utm_tif
    mesh_file = tmp_path / "m.vtu"
    assert main(["mesh", str(path), "-o", str(mesh_file), "-o", str(tmp_path / "m.xdmf"), "--depth", "2000", "-q", "--no-report"]) == 0
    assert main(["fe", str(mesh_file), "-q", "--no-report"]) == 0
    fe = json.loads((tmp_path / "m.fe.json").read_text())
    probe = next(p for p in fe["sigma_zz_probes"] if abs(p["depth_m"] - 1000.0) < 50.0)
    mat = next(iter(fe["materials"].values()))
    mesh = tm.read_mesh(mesh_file)
    col = np.flatnonzero(np.hypot(mesh.points[:, 0] - probe["x"], mesh.points[:, 1] - probe["y"]) < 1e-6)
    z = mesh.points[col, 2].max() - probe["depth_m"]
    args = [mat["young"], mat["poisson"], mat["density"], fe["gravity"], probe["x"] + 1e-3, probe["y"] + 1e-3, z]
    env = {"PATH": "/usr/bin:/bin", "PETSC_DIR": str(PETSC_DIR), "OMP_NUM_THREADS": "1"}
    run = subprocess.run([str(SYSTEM_PYTHON), "-c", DOLFINX_GRAVITY, str(tmp_path / "m.xdmf"), *map(str, args)],
                         env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["cells"] == mesh.n_tets and got["materials"] == sorted(np.unique(mesh.materials).tolist())
    assert got["facets"] == {str(t): int(c) for t, c in zip(*np.unique(mesh.face_tags, return_counts=True), strict=True)}
    assert got["sigma_zz"] == pytest.approx(probe["sigma_zz_Pa"], rel=0.01)


def test_partitioned_pvtu_is_balanced_conforming_and_reads_back_as_the_whole(tmp_path, faulted_layers, capsys):
    # `--partitions 4` with an OUT.pvtu: four METIS parts within 5 % of the mean, each piece with
    # GlobalNodeId / GlobalCellId and its interface nodes flagged as duplicates (vtkGhostType);
    # VTK's parallel reader reads all pieces; terramesh reads the union back as the whole mesh
    # (every tet once, shared nodes at one place) and `check` validates it.
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPUnstructuredGridReader, vtkXMLUnstructuredGridReader

    from terramesh.cli.main import main
    from terramesh.export.pvtu import partition

    mesh = faulted_layers
    src = tmp_path / "m.vtu"
    tm.write_mesh(mesh, src)
    parts = partition(mesh, 4)
    sizes = np.bincount(parts, minlength=4)
    assert sizes.min() > 0 and np.abs(sizes / sizes.mean() - 1).max() <= 0.05
    out = tmp_path / "p.pvtu"
    tm.write_mesh(mesh, out, partitions=4)
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == [f"p_{k}.vtu" for k in range(4)] + ["p_faces.vtu"]
    gids, ghosts, n_tets = [], 0, 0
    for k in range(4):
        r = vtkXMLUnstructuredGridReader()
        r.SetFileName(str(tmp_path / "p" / f"p_{k}.vtu"))
        r.Update()
        g = r.GetOutput()
        gids.append(vtk_to_numpy(g.GetPointData().GetArray("GlobalNodeId")))
        ghosts += int(vtk_to_numpy(g.GetPointData().GetArray("vtkGhostType")).sum())
        n_tets += int((vtk_to_numpy(g.GetCellData().GetArray("GlobalCellId")) >= 0).sum())
    assert n_tets == mesh.n_tets and np.array_equal(np.unique(np.concatenate(gids)), np.arange(mesh.n_points))
    assert ghosts == sum(len(g) for g in gids) - mesh.n_points  # every duplicate flagged once it is not the owner's
    pr = vtkXMLPUnstructuredGridReader()
    pr.SetFileName(str(out))
    pr.Update()
    assert pr.GetOutput().GetNumberOfCells() == mesh.n_tets
    # The faces file: every tagged face on its global nodes, with the piece of the tet it bounds.
    r = vtkXMLUnstructuredGridReader()
    r.SetFileName(str(tmp_path / "p" / "p_faces.vtu"))
    r.Update()
    g = r.GetOutput()
    bulk = vtk_to_numpy(g.GetPointData().GetArray("bulk_node_ids"))
    assert np.array_equal(bulk[vtk_to_numpy(g.GetCells().GetConnectivityArray()).reshape(-1, 3)], mesh.boundary_faces)
    owner, _ = tm.check.topology.face_owners(mesh.tets, mesh.boundary_faces)
    assert np.array_equal(vtk_to_numpy(g.GetCellData().GetArray("partition")), parts[owner])
    back = tm.read_mesh(out)
    assert np.array_equal(back.points, mesh.points) and np.array_equal(back.tets, mesh.tets)
    assert np.array_equal(back.materials, mesh.materials) and back.tag_names == mesh.tag_names
    assert np.array_equal(back.boundary_faces, mesh.boundary_faces) and np.array_equal(back.face_tags, mesh.face_tags)
    capsys.readouterr()
    assert main(["check", str(out)]) == 0 and "VALID" in capsys.readouterr().out
    (tmp_path / "p" / "p_2.vtu").unlink()  # a piece lost: said, exit 2
    assert main(["check", str(out)]) == 2 and "p_2.vtu" in capsys.readouterr().err


def _gmsh():
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize(["gmsh", "-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    return gmsh


def _gmsh_sees_the_partitions(out, mesh, parts):
    """gmsh's reader on a partitioned .msh: its partitions are ``parts`` (see the test below)."""
    shared = {}
    for k in range(4):
        for v in np.unique(mesh.tets[parts == k]):
            shared.setdefault(int(v), set()).add(k + 1)
    gmsh = _gmsh()
    try:
        gmsh.open(str(out))
        assert gmsh.model.getNumberOfPartitions() == 4
        tets_in = np.zeros(4, np.int64)
        for dim, tag in gmsh.model.getEntities(3):
            ps = gmsh.model.getPartitions(dim, tag)
            types, etags, _ = gmsh.model.mesh.getElements(dim, tag)
            if not len(ps):
                assert not len(types)  # (the model's volume: its mesh is on the partitions)
                continue
            assert len(ps) == 1 and list(types) == [4]
            got = np.asarray(etags[0], np.int64) - 1
            assert np.all(parts[got] == ps[0] - 1)
            parent = gmsh.model.getParent(dim, tag)
            assert set(mesh.materials[got].tolist()) == {parent[1]}
            assert list(gmsh.model.getPhysicalGroupsForEntity(dim, tag)) == [parent[1]]
            tets_in[ps[0] - 1] += len(got)
        assert tets_in.tolist() == np.bincount(parts).tolist()
        interface = 0
        for dim in (0, 1, 2):
            for d, tag in gmsh.model.getEntities(dim):
                ps = set(int(p) for p in gmsh.model.getPartitions(d, tag))
                if len(ps) < 2:
                    continue
                nodes, _, _ = gmsh.model.mesh.getNodes(d, tag)
                assert all(shared[int(n) - 1] == ps for n in nodes)
                interface += len(nodes)
        assert interface == sum(len(s) > 1 for s in shared.values()) > 0
        node_tags, xyz, _ = gmsh.model.mesh.getNodes()
        np.testing.assert_array_equal(np.reshape(xyz, (-1, 3)), mesh.points[np.asarray(node_tags, np.int64) - 1])
    finally:
        gmsh.finalize()


def test_partitioned_msh_is_what_gmsh_reads_as_partitions(tmp_path, faulted_layers, capsys):
    # `export M OUT.msh --partitions 4`: gmsh's own reader sees 4 partitions; each partition's
    # volume entities hold its METIS part's tets (within 5 % of the mean) under the material's
    # physical group, its surface entities the tagged faces of those tets; the interface
    # entities hold exactly the nodes each set of partitions shares; node tags are global ids.
    from terramesh.cli.main import main
    from terramesh.export._partition import partition

    mesh = faulted_layers
    src = tmp_path / "m.vtu"
    tm.write_mesh(mesh, src)
    out = tmp_path / "p.msh"
    assert main(["export", str(src), str(out), "--partitions", "4", "-q"]) == 0
    parts = partition(mesh, 4)
    assert np.abs(np.bincount(parts) / np.bincount(parts).mean() - 1).max() <= 0.05
    _gmsh_sees_the_partitions(out, mesh, parts)
    # terramesh reads it back whole, with its parts, and says so.
    back, got = tm.export.read_partitions(out)
    assert np.array_equal(got, parts) and np.array_equal(back.points, mesh.points) and np.array_equal(back.tets, mesh.tets)
    assert np.array_equal(back.boundary_faces, mesh.boundary_faces) and np.array_equal(back.face_tags, mesh.face_tags)
    capsys.readouterr()
    assert main(["check", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "VALID" in printed and f"partitions 4: {np.bincount(parts).min():,} .. {np.bincount(parts).max():,} tets" in printed
    assert main(["info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["partitions"]["tets"] == np.bincount(parts).tolist()


@pytest.mark.parametrize("binary", [1, 0])
def test_check_reads_a_msh_gmsh_partitioned(tmp_path, faulted_layers, capsys, binary):
    # The case: a user partitions terramesh's .msh in gmsh (binary or ASCII); `check`
    # reads it (was "corrupt file (np.int32(110))"), validates the union and lists the parts.
    from terramesh.cli.main import main

    mesh = faulted_layers
    src = tmp_path / "m.msh"
    tm.write_mesh(mesh, src)
    out = tmp_path / "g.msh"
    gmsh = _gmsh()
    try:
        gmsh.open(str(src))
        gmsh.model.mesh.partition(3)
        gmsh.option.setNumber("Mesh.Binary", binary)
        gmsh.write(str(out))
    finally:
        gmsh.finalize()
    capsys.readouterr()
    assert main(["check", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "VALID" in printed and "partitions 3:" in printed
    back, parts = tm.export.read_partitions(out)
    assert np.bincount(parts).sum() == mesh.n_tets and len(np.bincount(parts)) == 3
    # (binary: bit-exact; gmsh's ASCII has 16 significant digits)
    np.testing.assert_allclose(back.points, mesh.points, rtol=0 if binary else 1e-15)
    np.testing.assert_array_equal(back.tets, mesh.tets)  # (gmsh keeps the element tags: the order)
    assert back.tag_names == mesh.tag_names and back.material_names == mesh.material_names
    a = sorted(zip(map(tuple, np.sort(mesh.boundary_faces, axis=1).tolist()), mesh.face_tags.tolist(), strict=True))
    b = sorted(zip(map(tuple, np.sort(back.boundary_faces, axis=1).tolist()), back.face_tags.tolist(), strict=True))
    assert a == b


def test_binned_partition_is_balanced_and_the_pieces_are_the_whole(tmp_path, faulted_layers, monkeypatch):
    # Beyond DUAL_MAX_TETS the parts come from METIS on a grid of spatial bins: still within
    # 5 % of the mean, and the pieces (written from them) read back as the whole mesh.
    from terramesh.export import _partition

    mesh = faulted_layers
    for n in (2, 4, 7):
        sizes = np.bincount(_partition.partition(mesh, n, method="bins"), minlength=n)
        assert sizes.min() > 0 and np.abs(sizes / sizes.mean() - 1).max() <= 0.05, (n, sizes)
    monkeypatch.setattr(_partition, "DUAL_MAX_TETS", 0)
    tm.write_mesh(mesh, tmp_path / "b.pvtu", partitions=4)
    back, parts = tm.export.read_partitions(tmp_path / "b.pvtu")
    assert np.array_equal(back.tets, mesh.tets) and np.array_equal(parts, _partition.partition(mesh, 4))
    tm.write_mesh(mesh, tmp_path / "b.msh", partitions=4)
    back, got = tm.export.read_partitions(tmp_path / "b.msh")
    assert np.array_equal(back.tets, mesh.tets) and np.array_equal(got, parts)


def test_mesh_writes_the_same_parts_to_pvtu_and_msh(tmp_path, utm_tif, capsys):
    # `terramesh mesh DEM -o p.pvtu -o p.msh --partitions 3`: one partition, in both files.
    from terramesh.cli.main import main

    path, *_ = utm_tif
    argv = ["mesh", str(path), "--depth", "2000", "-o", str(tmp_path / "p.pvtu"), "-o", str(tmp_path / "p.msh"), "--partitions", "3"]
    assert main([*argv, "-q", "--no-report"]) == 0
    a, pa = tm.export.read_partitions(tmp_path / "p.pvtu")
    b, pb = tm.export.read_partitions(tmp_path / "p.msh")
    assert np.array_equal(a.tets, b.tets) and np.array_equal(pa, pb) and len(np.bincount(pa)) == 3
    assert np.abs(np.bincount(pa) / np.bincount(pa).mean() - 1).max() <= 0.05


def test_a_pvtu_too_big_to_assemble_here_is_refused_before_reading(tmp_path, faulted_layers, capsys, monkeypatch):
    # Its tets counted from the pieces' headers, before any piece is read: one line, exit 2.
    from terramesh.cli.main import main
    from terramesh.export import pvtu

    out = tmp_path / "p.pvtu"
    tm.write_mesh(faulted_layers, out, partitions=2)
    monkeypatch.setattr(pvtu, "READ_BYTES_PER_TET", 10**12)
    capsys.readouterr()
    assert main(["check", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"'p.pvtu' of {faulted_layers.n_tets:,} tets" in err[0] and "this machine can assemble" in err[0], err


def _gmsh_box(path: Path, names) -> Path:
    """A 2 x 1.5 x 1 km box meshed by gmsh itself, each side its own physical surface
    (``names(side, entity)`` -> (tag, name)) and the volume physical 40 'rock'."""
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.occ.addBox(0, 0, -1000, 2000, 1500, 1000)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 250)
        gmsh.model.addPhysicalGroup(3, [1], tag=40, name="rock")
        for _, t in gmsh.model.getEntities(2):
            x0, y0, z0, x1, y1, z1 = gmsh.model.getBoundingBox(2, t)
            side = (
                ("top" if z0 > -500 else "bottom")
                if z1 - z0 < 1e-6
                else ("west" if x0 < 1000 else "east")
                if x1 - x0 < 1e-6
                else ("south" if y0 < 700 else "north")
            )
            tag, name = names(side, t)
            gmsh.model.addPhysicalGroup(2, [t], tag=tag, name=name)
        gmsh.model.mesh.generate(3)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    return path


def test_a_gmsh_block_is_checked_by_its_tags_names_not_their_numbers(tmp_path, capsys):
    """A block gmsh meshed, its sides physical surfaces named top/bottom/west/... but numbered
    its own way (11-16), is VALID for `terramesh check`: faces are found by the names the file
    gives (it was INVALID — walls, volume identity and tags looked up as ids 1-6). Numbered
    2-7 and named s1..s6, none is taken for a wall (it said 'bottom spans -1000..0')."""
    from terramesh.cli.main import main

    named = _gmsh_box(tmp_path / "named.msh", lambda side, t: (10 + t, side))
    assert main(["check", str(named), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["valid"] and rep["checks"]["walls_planar"] and rep["checks"]["volume_identity"]
    other = _gmsh_box(tmp_path / "other.msh", lambda side, t: (1 + t, f"s{t}"))
    assert main(["check", str(other), "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    walls = rep["details"]["walls_planar"]["value"]
    assert walls == [f"no {w} faces" for w in ("bottom", "west", "east", "south", "north")]
    assert rep["details"]["tags_named"]["value"] == ["top", "bottom", "west", "east", "south", "north"]


def test_fe_on_a_gmsh_block_names_its_tags_and_prints_without_a_top(tmp_path, capsys):
    """`terramesh fe` on meshes from elsewhere: a block whose faces carry no named tag is
    refused saying so (it listed terramesh's six default names as the mesh's, and a condition
    on another name as 'unknown' among them); a gmsh block under other names lists those; held
    by one of them and without a 'top', it solves and its summary says there is no surface
    stress (it ended in a TypeError traceback)."""
    import meshio

    from terramesh.cli.main import main

    box = _gmsh_box(tmp_path / "box.msh", lambda side, t: (1 + t, f"s{t}"))
    m = tm.read_mesh(box)
    bare = tmp_path / "bare.vtu"
    meshio.write(bare, meshio.Mesh(m.points, [("tetra", m.tets)]))
    out = ["-o", str(tmp_path / "fe.vtu"), "--no-report", "--overwrite"]
    assert main(["fe", str(bare), *out]) == 2
    assert "no face of the mesh carries a named tag" in capsys.readouterr().err
    assert main(["fe", str(bare), *out, "--boundary", "s1=fixed"]) == 2
    assert "on a mesh whose faces carry none" in capsys.readouterr().err
    assert main(["fe", str(box), *out]) == 2
    assert "of the mesh's tags (s1, s2, s3, s4, s5, s6) none held" in capsys.readouterr().err
    bottom = next(m.tag_names[t] for t in np.unique(m.face_tags) if np.all(m.points[m.boundary_faces[m.face_tags == t], 2] == -1000.0))
    assert main(["fe", str(box), *out, "--boundary", f"{bottom}=fixed"]) == 0
    printed = capsys.readouterr().out
    assert "no surface-parallel stress (no faces tagged 'top')" in printed and "max settlement" in printed
    # its report: the figures it can draw, no surface-stress map (it was refused, exit 2, the result left)
    assert main(["fe", str(box), "-o", str(tmp_path / "rep.vtu"), "-q", "--boundary", f"{bottom}=fixed"]) == 0
    figures = {p.name for p in (tmp_path / "rep_report").iterdir()}
    assert "stress_section.png" in figures and "stress_map.png" not in figures


def test_check_reads_an_ogs_bulk_mesh_with_its_boundary_meshes(tmp_path, faulted_layers, capsys):
    """`terramesh check` of the bulk mesh of an OpenGeoSys export reads the boundary meshes
    beside it (``OUT_<tag>.vtu``, their bulk_node_ids into it) as its faces, each tagged by its
    name, and MaterialIDs as its materials: the layered, faulted block checks VALID with every
    face and material it had (it read the bulk alone: its tags missing, INVALID)."""
    from terramesh.cli.main import main

    mesh = faulted_layers
    src = tmp_path / "m.vtu"
    tm.write_mesh(mesh, src)
    assert main(["export", str(src), str(tmp_path / "ogs.vtu"), "--ogs", "-q"]) == 0
    assert main(["check", str(tmp_path / "ogs.vtu"), "--json"]) == 0, capsys.readouterr().out
    assert json.loads(capsys.readouterr().out)["valid"]
    back = tm.read_mesh(tmp_path / "ogs.vtu")
    np.testing.assert_array_equal(back.materials, mesh.materials)

    def named(m):
        return sorted((m.tag_names[int(t)], *sorted(f)) for f, t in zip(m.boundary_faces.tolist(), m.face_tags.tolist(), strict=True))

    assert named(back) == named(mesh)
