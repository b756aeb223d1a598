"""Every exporter round-trips, and each format's reference reader opens what we write."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from pyproj import CRS

import terramesh as tm
from terramesh.errors import InputError, OutputExistsError
from terramesh.export import write_mesh

UTM = CRS.from_epsg(32638)


@pytest.fixture(scope="module")
def mesh():
    nx, ny = 7, 5
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    z = 1200 + 40.0 * i - 25.0 * j + 60 * np.sin(i * j)
    g = tm.Grid(500_000 + 100.0 * np.arange(nx), 4_100_000 + 80.0 * np.arange(ny), z, UTM)
    s = tm.triangulate_surface(g, diagonal="best_fit")
    sh = tm.close_shell(s, tm.make_layering(s.points[:, 2], depth=2500.0, layers=4))
    m = tm.tetrahedralize(sh, materials={1: "granite"})
    meta = dict(m.meta, source="synthetic", source_sha256="0" * 64, parameters={"layers": 4})
    return dataclasses.replace(m, crs=UTM, meta=meta)


def same(a: tm.TetMesh, b: tm.TetMesh, exact=True):
    if exact:
        np.testing.assert_array_equal(a.points, b.points)
    else:
        np.testing.assert_allclose(a.points, b.points, rtol=1e-15, atol=1e-9)
    np.testing.assert_array_equal(a.tets, b.tets)
    np.testing.assert_array_equal(a.materials, b.materials)
    fa = {(tuple(np.roll(f, -np.argmin(f))), t) for f, t in zip(a.boundary_faces.tolist(), a.face_tags.tolist(), strict=True)}
    fb = {(tuple(np.roll(f, -np.argmin(f))), t) for f, t in zip(b.boundary_faces.tolist(), b.face_tags.tolist(), strict=True)}
    assert fa == fb  # same faces, same orientation (up to rotation), same tags
    assert a.tag_names == b.tag_names and a.material_names == b.material_names


def _every_format():
    from terramesh.export import FORMATS
    from terramesh.export.meshio_io import ROUND_TRIP

    cases = [(s, {}) for s in FORMATS if s != ".pvtu"] + [(".vtu", {"compression": "zlib"}), (".pvtu", {"partitions": 3})]
    return cases + [(".msh", {"partitions": 3})] + [(s, {}) for s in ROUND_TRIP]


@pytest.fixture(scope="module")
def two_materials(mesh):
    mats = np.where(np.arange(mesh.n_tets) % 5 == 0, 3, 1).astype(np.int32)
    return dataclasses.replace(mesh, materials=mats, material_names={1: "granite", 3: "basalt"})


@pytest.mark.parametrize("suffix,opts", _every_format(), ids=lambda v: v if isinstance(v, str) else "-".join(map(str, v.items())))
def test_every_format_round_trips(tmp_path, two_materials, suffix, opts):
    """Every output terramesh accepts, written and read back: points bit-exact (every format
    here stores binary doubles, or 17 digits in .inp), tets in their order, materials and tags
    where the format keeps them (meshio_io.KEEPS, no more and no less), names, CRS and the
    provenance in terramesh's own formats; no temporary left behind."""
    from terramesh.export import FORMATS
    from terramesh.export.meshio_io import keeps

    mesh = two_materials
    out = tmp_path / f"m{suffix}"
    files = write_mesh(mesh, out, **opts)
    assert files[0] == out and all(f.exists() for f in files)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries
    back = tm.read_mesh(out)
    np.testing.assert_array_equal(back.points, mesh.points)
    np.testing.assert_array_equal(back.tets, mesh.tets)
    ours = suffix in FORMATS
    kept = {"materials", "tags"} if ours else keeps(out)
    assert np.array_equal(back.materials, mesh.materials) == ("materials" in kept)

    def faces(m):
        return sorted((tuple(np.roll(f, -np.argmin(f))), t) for f, t in zip(m.boundary_faces.tolist(), m.face_tags.tolist(), strict=True))

    assert (faces(back) == faces(mesh)) == ("tags" in kept)  # same faces, same orientation, same tags
    if ours:
        assert back.tag_names == mesh.tag_names and back.material_names == mesh.material_names
        assert back.crs == UTM and back.meta.get("source_sha256") == "0" * 64
        assert back.lattice == mesh.lattice and back.lattice.kind == "uniform"
        # (the two materials are arbitrary, not layers: validation says so for both alike)
        before, after = tm.validate(mesh), tm.validate(back)
        assert {k: c.passed for k, c in before.checks.items()} == {k: c.passed for k, c in after.checks.items()}


def test_gmsh_reads_msh_and_lists_the_names(tmp_path, mesh):
    gmsh = pytest.importorskip("gmsh")
    out = tmp_path / "m.msh"
    write_mesh(mesh, out)
    gmsh.initialize(["gmsh", "-noenv"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(out))
        names = {(d, gmsh.model.getPhysicalName(d, t)) for d, t in gmsh.model.getPhysicalGroups()}
        assert names == {(3, "granite"), (2, "top"), (2, "bottom"), (2, "west"), (2, "east"), (2, "south"), (2, "north")}
        types, tags, nodes = gmsh.model.mesh.getElements(3)
        assert list(types) == [4] and len(tags[0]) == mesh.n_tets
        for d, t in gmsh.model.getPhysicalGroups(2):
            name = gmsh.model.getPhysicalName(d, t)
            ents = gmsh.model.getEntitiesForPhysicalGroup(d, t)
            n = sum(len(gmsh.model.mesh.getElements(d, e)[1][0]) for e in ents)
            assert n == int(np.count_nonzero(mesh.face_tags == tm.records.TAG_IDS[name]))
        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        np.testing.assert_array_equal(coords.reshape(-1, 3)[np.argsort(node_tags)], mesh.points)
    finally:
        gmsh.finalize()


def _vtk_grid(path):
    import vtk

    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(path))
    r.Update()
    return r.GetOutput()


def _vtk_strings(array):
    return [array.GetValue(i) for i in range(array.GetNumberOfValues())]


def test_vtk_reads_vtu(tmp_path, mesh):
    """The .vtu as ParaView sees it (VTK's own reader): tets only, names as text; the faces
    in the companion, each on the volume's node it names."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    for comp in (None, "zlib"):
        out = tmp_path / f"m_{comp}.vtu"
        assert write_mesh(mesh, out, compression=comp) == [out, tmp_path / f"m_{comp}_faces.vtu"]
        ug = _vtk_grid(out)
        assert ug.GetNumberOfPoints() == mesh.n_points and ug.GetNumberOfCells() == mesh.n_tets
        assert set(vtk_to_numpy(ug.GetDistinctCellTypesArray()).tolist()) == {vtk.VTK_TETRA}
        np.testing.assert_array_equal(vtk_to_numpy(ug.GetPoints().GetData()), mesh.points)
        np.testing.assert_array_equal(vtk_to_numpy(ug.GetCellData().GetArray("material")), mesh.materials)
        names = ug.GetCellData().GetAbstractArray("material_name")
        assert isinstance(names, vtk.vtkStringArray) and names.GetNumberOfValues() == mesh.n_tets
        assert set(_vtk_strings(names)) == {mesh.material_names[int(i)] for i in np.unique(mesh.materials)}
        fd = ug.GetFieldData()
        crs = fd.GetAbstractArray("crs_wkt")
        assert isinstance(crs, vtk.vtkStringArray) and CRS.from_wkt(crs.GetValue(0)).to_epsg() == 32638
        assert json.loads(fd.GetAbstractArray("terramesh").GetValue(0))["meta"]["source"] == "synthetic"
        ids = vtk_to_numpy(fd.GetArray("material_ids")).tolist()
        assert dict(zip(ids, _vtk_strings(fd.GetAbstractArray("material_names")), strict=True)) == mesh.material_names
        ids = vtk_to_numpy(fd.GetArray("tag_ids")).tolist()
        assert dict(zip(ids, _vtk_strings(fd.GetAbstractArray("tag_names")), strict=True)) == mesh.tag_names
        assert fd.GetAbstractArray("faces_file").GetValue(0) == f"m_{comp}_faces.vtu"
        # VTK's own cell volumes agree with ours (and are positive: same orientation convention).
        q = vtk.vtkMeshQuality()
        q.SetInputData(ug)
        q.SetTetQualityMeasureToVolume()
        q.Update()
        vol = vtk_to_numpy(q.GetOutput().GetCellData().GetArray("Quality"))
        np.testing.assert_allclose(vol, tm.check.geometry.signed_volumes(mesh.points, mesh.tets), rtol=1e-9)
        # The companion: triangles only, each tagged by id and by name, on the volume's nodes.
        fg = _vtk_grid(tmp_path / f"m_{comp}_faces.vtu")
        assert fg.GetNumberOfCells() == len(mesh.boundary_faces)
        assert set(vtk_to_numpy(fg.GetDistinctCellTypesArray()).tolist()) == {vtk.VTK_TRIANGLE}
        bulk = vtk_to_numpy(fg.GetPointData().GetArray("bulk_node_ids"))
        np.testing.assert_array_equal(vtk_to_numpy(fg.GetPoints().GetData()), mesh.points[bulk])
        conn = vtk_to_numpy(fg.GetCells().GetConnectivityArray()).reshape(-1, 3)
        np.testing.assert_array_equal(bulk[conn], mesh.boundary_faces)
        tags = vtk_to_numpy(fg.GetCellData().GetArray("boundary_tag"))
        np.testing.assert_array_equal(tags, mesh.face_tags)
        assert _vtk_strings(fg.GetCellData().GetAbstractArray("tag_name")) == [mesh.tag_names[int(t)] for t in tags]
        assert CRS.from_wkt(fg.GetFieldData().GetAbstractArray("crs_wkt").GetValue(0)).to_epsg() == 32638


def test_vtu_companion_missing_or_foreign(tmp_path, mesh):
    """A volume whose faces file is gone, or belongs to another mesh, is refused by name."""
    from dataclasses import replace

    out = tmp_path / "m.vtu"
    write_mesh(mesh, out)
    write_mesh(replace(mesh, points=mesh.points + 1.0), tmp_path / "o.vtu")
    (tmp_path / "o_faces.vtu").replace(tmp_path / "m_faces.vtu")
    with pytest.raises(InputError, match="another mesh's faces"):
        tm.read_mesh(out)
    (tmp_path / "m_faces.vtu").unlink()
    with pytest.raises(InputError, match="expected the faces file 'm_faces.vtu'"):
        tm.read_mesh(out)


def test_vtu_names_unicode_and_unnamed_ids(tmp_path, mesh):
    """Material names in any script, and ids without a name, come out as text per cell."""
    from dataclasses import replace

    vtk = pytest.importorskip("vtk")
    mats = np.where(np.arange(mesh.n_tets) % 3 == 0, 7, 2).astype(np.int32)
    named = replace(mesh, materials=mats, material_names={2: "گرانیت Tabriz", 9: "unused"})
    out = tmp_path / "u.vtu"
    write_mesh(named, out)
    grid = _vtk_grid(out)
    assert _vtk_strings(grid.GetCellData().GetAbstractArray("material_name")) == ["material_7" if m == 7 else "گرانیت Tabriz" for m in mats]
    assert isinstance(grid.GetFieldData().GetAbstractArray("material_names"), vtk.vtkStringArray)
    back = tm.read_mesh(out)
    assert back.material_names == named.material_names
    np.testing.assert_array_equal(back.materials, mats)


def test_meshio_reads_msh(tmp_path, mesh):
    """meshio users (who cannot read the .vtu's String arrays) read the .msh: tets, faces,
    their physical groups."""
    import meshio

    out = tmp_path / "m.msh"
    write_mesh(mesh, out)
    m = meshio.read(out)
    np.testing.assert_array_equal(m.cells_dict["tetra"], mesh.tets)
    got = zip(m.cells_dict["triangle"].tolist(), m.cell_data_dict["gmsh:physical"]["triangle"].tolist(), strict=True)
    want = zip(mesh.boundary_faces.tolist(), mesh.face_tags.tolist(), strict=True)
    assert sorted((tuple(f), t) for f, t in got) == sorted((tuple(f), t) for f, t in want)  # (grouped by tag in the file)


def test_inp_sets_and_surfaces(tmp_path, mesh):
    out = tmp_path / "m.inp"
    write_mesh(mesh, out)
    text = out.read_text()
    for name in ("TOP", "BOTTOM", "WEST", "EAST", "SOUTH", "NORTH"):
        assert f"*NSET, NSET={name}\n" in text and f"*SURFACE, NAME={name}, TYPE=ELEMENT" in text
        assert f"*ELSET, ELSET={name}_ELEMENTS" in text
    assert "*ELSET, ELSET=GRANITE" in text and "*ELEMENT, TYPE=C3D4, ELSET=EALL" in text
    import meshio

    m = meshio.read(out, file_format="abaqus")
    np.testing.assert_array_equal(m.cells_dict["tetra"], mesh.tets)


def test_no_overwrite_and_atomic_failure(tmp_path, mesh, monkeypatch):
    out = tmp_path / "m.vtu"
    write_mesh(mesh, out)
    before = out.read_bytes()
    with pytest.raises(OutputExistsError):
        write_mesh(mesh, out)
    write_mesh(mesh, out, overwrite=True)
    assert out.read_bytes() == before  # deterministic: byte-identical
    # A failure halfway through a write leaves neither the file nor a temporary behind.
    from terramesh.export import vtu

    real = vtu._offsets

    def boom(n, k, dtype):  # the volume is written, its faces file fails: neither stays
        if k == 3:
            raise RuntimeError("disk full")
        return real(n, k, dtype)

    monkeypatch.setattr(vtu, "_offsets", boom)
    with pytest.raises(RuntimeError):
        write_mesh(mesh, tmp_path / "new.vtu")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.vtu", "m_faces.vtu"]
    with pytest.raises(InputError, match="folder"):
        write_mesh(mesh, tmp_path / "nope" / "m.vtu")


@pytest.mark.parametrize("suffix", [".vtu", ".msh", ".inp", ".xdmf"])
def test_the_crs_travels_through_the_python_api(tmp_path, suffix):
    # grid -> surface -> shell -> lattice keeps the grid's CRS, and every format stores it
    # (it was lost on the way once: `terramesh info` said CRS None for the README's example).
    from terramesh.volume.graded import graded_lattice, make_plan

    g = tm.Grid(500_000 + 100.0 * np.arange(6), 4_100_000 + 80.0 * np.arange(5), np.full((6, 5), 900.0), UTM)
    s = tm.triangulate_surface(g)
    assert s.crs == UTM
    uniform = tm.tetrahedralize(tm.close_shell(s, tm.make_layering(s.points[:, 2], depth=500.0, layers=2)))
    graded = graded_lattice(s, make_plan(6, 5, 80.0, 500.0), z_ref=900.0, flatten_depth=500.0)
    for kind, m in (("uniform", uniform), ("graded", graded)):
        assert m.crs == UTM and m.lattice.kind == kind
        out = tmp_path / f"{kind}{suffix}"
        write_mesh(m, out)
        back = tm.read_mesh(out)
        assert back.crs == UTM and back.lattice.kind == kind, (kind, suffix)


def test_outputs_are_placed_together_and_never_over_another_runs_file(tmp_path, utm_tif):
    # Two runs racing for one name: the later one to place its files finds the other's
    # there, refuses, and removes what it had placed itself — its outputs appear all
    # together or not at all, and the other run's file is untouched; no temporaries left.
    from terramesh.errors import OutputExistsError
    from terramesh.export import transaction

    path, *_ = utm_tif
    m = tm.build_mesh(tm.MeshConfig(dem=str(path), depth=2000.0)).mesh
    a, b = tmp_path / "x.vtu", tmp_path / "x.msh"
    with pytest.raises(OutputExistsError, match="x.msh"), transaction():
        tm.write_mesh(m, a)
        tm.write_mesh(m, b)
        assert not a.exists() and not b.exists()  # staged, not placed yet
        b.write_text("the other run's file")  # placed meanwhile by another run
    assert not a.exists() and b.read_text() == "the other run's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["utm.tif", "x.msh"]
    # without a transaction a single write is still no-replace at the moment it is placed
    with transaction():
        tm.write_mesh(m, a)
    assert a.exists()
    with pytest.raises(OutputExistsError):
        tm.write_mesh(m, a)


def test_an_interrupted_report_leaves_no_folder(tmp_path, utm_tif, monkeypatch):
    from terramesh.report import html, make_report

    path, *_ = utm_tif
    m = tm.build_mesh(tm.MeshConfig(dem=str(path), depth=2000.0)).mesh

    def fail(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(html, "figure_section", fail)
    with pytest.raises(KeyboardInterrupt):
        make_report(m, tmp_path / "r_report")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["utm.tif"]
    monkeypatch.undo()
    files = make_report(m, tmp_path / "r_report")
    assert all(f.is_file() and f.parent == tmp_path / "r_report" for f in files)


def test_meshio_chatter_goes_through_the_log(tmp_path, utm_tif, capsys, monkeypatch):
    # meshio prints its warnings to stderr itself; terramesh logs them (prefixed, one line
    # each) so that -q silences them; a format that drops the tags is said, once.
    import meshio

    from terramesh.cli.main import main

    path, *_ = utm_tif
    assert main(["mesh", str(path), "--depth", "2000", "-o", str(tmp_path / "a.cgns"), "--no-report"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "terramesh: WARNING: a.cgns keeps the points and tets but not the materials or the tags: "
        "write .vtu, .msh, .exo, .inp or .xdmf to keep them"
    ]
    assert main(["mesh", str(path), "--depth", "2000", "-o", str(tmp_path / "b.cgns"), "--no-report", "-q"]) == 0
    assert capsys.readouterr().err == ""
    real = meshio.write

    def chatty(*a, **k):
        import sys

        print("Warning: first thing\nWarning: second thing", file=sys.stderr)
        return real(*a, **k)

    monkeypatch.setattr(meshio, "write", chatty)
    assert main(["mesh", str(path), "--depth", "2000", "-o", str(tmp_path / "c.vtk"), "--no-report"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["terramesh: WARNING: meshio: first thing", "terramesh: WARNING: meshio: second thing"]


@pytest.mark.parametrize("chunks", [False, True])
def test_fast_text_is_exactly_printf(monkeypatch, chunks):
    """The .inp's numbers from export/_text.py's kernels: integers exactly as %d; floats
    exactly as %.17g (17 significant digits, trailing zeros dropped, -0 kept), reading back bit
    for bit, in at most CalculiX's 20 characters, at every magnitude and exponent edge used."""
    from terramesh.export import _text

    if chunks:  # (many chunks of many parallel blocks, each block's text where it belongs)
        monkeypatch.setattr(_text, "ROWS", 1000)
        monkeypatch.setattr(_text, "BLOCK", 37)
    rng = np.random.default_rng(7)
    ints = np.concatenate([[0, 1, 9, 10, 99, 100, 9999, 10_000, 99_999_999, 10**8, 10**12 + 7, 10**17 - 1], rng.integers(0, 10**9, 5000)])
    rows = ints.reshape(-1, 4)
    want = ("%d, %d, %d, S%d\n" * len(rows)) % tuple(rows.ravel().tolist())
    assert _text.int_lines(rows, [b", ", b", ", b", S", b"\n"]) == want.encode()
    # numbered lines and 1-based values of an int32 array, as .inp writes its elements
    small = rng.integers(0, 2**31 - 1, (3001, 4)).astype(np.int32)
    want = "".join("%d, %d, %d, %d, %d\n" % (i + 7, *(int(v) + 1 for v in r)) for i, r in enumerate(small))
    assert _text.int_lines(small, [b", "] * 4 + [b"\n"], first=7, add=1) == want.encode()
    edges = [0.0, -0.0, 0.1, 0.5, 1.0, 10.0, 1200.0, 0.30000000000000004, 0.9999999999999999, 9.999999999999999e16, 1e16, 99999999999999.99]
    mags = 10.0 ** rng.uniform(-1, 17, 30000) * rng.choice([-1.0, 1.0], 30000)
    x = np.concatenate([edges, mags, rng.uniform(-1e7, 1e7, 30000), np.nextafter(10.0 ** np.arange(0, 17), 0), 10.0 ** np.arange(-1, 17)])
    x = x[(x == 0) | ((np.abs(x) >= _text.FLOAT_MIN) & (np.abs(x) < _text.FLOAT_MAX))]
    x = np.resize(x, (len(x) // 3 * 3,)).reshape(-1, 3)
    text = _text.node_lines(5, x).decode()
    want = "".join(f"{i + 5}, %.17g, %.17g, %.17g\n" % tuple(r) for i, r in enumerate(x.tolist()))
    assert text == want
    fields = [f for line in text.splitlines() for f in line.split(", ")[1:]]
    back = np.array([float(f) for f in fields]).reshape(-1, 3)
    assert np.array_equal(back, x) and np.array_equal(np.signbit(back), np.signbit(x)) and max(map(len, fields)) <= 20


def _streamed(path, data: bytes, cuts) -> bool:
    """``data`` written through a StreamingFile in pieces cut at ``cuts``; whether it went direct."""
    from terramesh.export._direct import StreamingFile

    with StreamingFile(path) as f:
        for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
            assert f.write(memoryview(data)[a:b]) == b - a
    return f.direct


@pytest.mark.parametrize("extra", [0, 1, 4095, 4096, 4097, -1])
def test_streaming_files_hold_exactly_the_bytes_written(tmp_path, monkeypatch, extra):
    """A tiled run's pieces go past the page cache (O_DIRECT: whole aligned blocks, the last
    padded, the file then cut back): the file holds exactly the bytes written, at every length
    about a block and a stage, however the writes are cut."""
    from terramesh.export import _direct

    monkeypatch.setattr(_direct, "STAGE", 1 << 16)  # (several stages in a small file)
    rng = np.random.default_rng(extra + 2)
    for n in (0, 1, 100, 4096 + extra, (1 << 16) + extra, 3 * (1 << 16) + extra):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        cuts = np.sort(rng.integers(0, n + 1, 7)).tolist()
        p = tmp_path / f"s{n}.bin"
        _streamed(p, data, cuts)
        assert p.read_bytes() == data, n


def test_streaming_files_fall_back_to_the_page_cache(tmp_path, monkeypatch):
    """A file system that refuses O_DIRECT at the open (tmpfs on older kernels, some FUSE) or
    at a write (a device with larger blocks) gets the same bytes through the page cache; other
    errors (a full disk) are raised, and a failed write leaves what was staged unwritten."""
    import errno
    import os

    from terramesh.export import _direct

    if not getattr(os, "O_DIRECT", 0):
        pytest.skip("no O_DIRECT on this system: every StreamingFile is buffered (test_streaming_files_hold_... covers it)")
    monkeypatch.setattr(_direct, "STAGE", 1 << 16)
    data = np.random.default_rng(3).integers(0, 256, 5 * (1 << 16) + 123, dtype=np.uint8).tobytes()
    real_open, real_write = os.open, os.write

    def no_direct_open(path, flags, *a):
        if flags & os.O_DIRECT:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_open(path, flags, *a)

    monkeypatch.setattr(os, "open", no_direct_open)
    assert not _streamed(tmp_path / "a.bin", data, [10, 70_000])
    assert (tmp_path / "a.bin").read_bytes() == data
    monkeypatch.setattr(os, "open", real_open)
    calls = []

    def refuse_the_second(fd, buf):
        calls.append(len(buf))
        if len(calls) == 2:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_write(fd, buf)

    monkeypatch.setattr(os, "write", refuse_the_second)
    direct_here = _streamed(tmp_path / "b.bin", data, [1, 2, 200_000])
    assert (tmp_path / "b.bin").read_bytes() == data
    assert len(calls) > 2 and not direct_here  # (direct until the refusal, buffered after it)

    def full(fd, buf):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(OSError) as err:
        _streamed(tmp_path / "c.bin", data, [])
    assert err.value.errno == errno.ENOSPC
    monkeypatch.setattr(os, "write", real_write)
    assert (tmp_path / "c.bin").stat().st_size == 0  # (nothing staged was written after the error)


def test_one_material_is_a_broadcast_and_every_format_writes_it(tmp_path, mesh):
    """A lattice of one material holds its ids as a read-only broadcast of the id (no memory:
    4 B/tet of the graded default's 48); the record keeps it through ``replace``, makes any
    other array C-contiguous and read-only, and every format writes the same ids as from a
    real array."""
    from terramesh.export.meshio_io import keeps

    assert mesh.materials.strides == (0,) and not mesh.materials.flags.writeable
    assert dataclasses.replace(mesh, meta={}).materials.strides == (0,)
    full = dataclasses.replace(mesh, materials=np.ones(mesh.n_tets, np.int32))
    assert full.materials.flags.c_contiguous and not full.materials.flags.writeable
    strided = np.lib.stride_tricks.as_strided(np.array([1], np.int32), (mesh.n_tets,), (0,))
    assert not dataclasses.replace(mesh, materials=strided).materials.flags.writeable
    for k, (suffix, opts) in enumerate(_every_format()):
        a, b = tmp_path / f"a{k}{suffix}", tmp_path / f"b{k}{suffix}"
        write_mesh(mesh, a, **opts)
        write_mesh(full, b, **opts)
        ra, rb = tm.read_mesh(a), tm.read_mesh(b)
        np.testing.assert_array_equal(ra.materials, rb.materials)
        if suffix in {".vtu", ".msh", ".inp", ".exo", ".xdmf", ".pvtu"} or "materials" in keeps(a):
            np.testing.assert_array_equal(ra.materials, np.ones(mesh.n_tets, np.int32))
        if suffix == ".vtu":  # (the material_name strings too: byte for byte, under one name)
            one, two = tmp_path / f"one{k}", tmp_path / f"two{k}"
            for folder, m in ((one, mesh), (two, full)):
                folder.mkdir()
                write_mesh(m, folder / "m.vtu", **opts)
            assert (one / "m.vtu").read_bytes() == (two / "m.vtu").read_bytes()
