"""Stage 6: a report of named checks, each computed independently of how the mesh was built.

Checks (name -> what must hold):

``positive_volumes``     every signed volume > 0 (``dot(b-a, cross(c-a, d-a))``)
``no_degenerate_tets``   no tet repeats a node
``no_unused_nodes``      every node belongs to a tet
``no_duplicate_nodes``   no two nodes share coordinates (to 1e-9 of the block size)
``faces_conform``        every triangular face lies in 1 or 2 tets
``no_misfits``           faces in 2 tets are seen with opposite orientations (no overlap)
``boundary_closed``      the boundary is a closed, consistently oriented 2-manifold, Euler
                         characteristic 2 (the surface of a ball)
``boundary_tagged``      the faces in one tet are exactly the recorded outer boundary faces,
                         each oriented outward (orientation compared as a permutation parity)
``divergence_theorem``   the boundary's enclosed volume equals the sum of tet volumes
``volume_identity``      the sum of tet volumes equals the exact volume under the
                         piecewise-linear top surface (relative error <= 1e-12)
``walls_planar``         bottom faces at one z, west/east at one x, south/north at one y
``tags_named``           every face tag has a name; top/bottom/west/east/south/north present
``boundary_equals_shell`` (with a shell) the outer boundary is the shell, by coordinates (the
                         sides of split faults, outer faces inside the block, left out)
``top_on_dem``           (with a grid) top nodes lie on the DEM (<= 1e-6 m), and on a
                         structured surface they are exactly the grid's nodes
"""

from __future__ import annotations

import functools
import logging
import math
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from terramesh.check.geometry import axis_bounds, enclosed_volume, signed_volumes, total_volume, volume_under
from terramesh.check.quality import mesh_quality, quality_per_material, quality_summary, sliver_place
from terramesh.check.topology import (
    TET_FACES,
    face_census,
    face_rows,
    marked,
    pair_faces,
    row_faces,
    row_view,
    surface_topology,
    triangle_edges,
)
from terramesh.compiled import argsort, ids, sort
from terramesh.compiled import threads as threads_of_kernels
from terramesh.records import TAGS, TetMesh
from terramesh.resources import release_freed_memory

log = logging.getLogger(__name__)

#: The tags every block has (by name: ``tags_named``, the walls, the top under which the volume is exact).
STANDARD_TAGS = ("top", "bottom", "west", "east", "south", "north")
VOLUME_RTOL = 1e-12
#: Most bytes per tet the validation allocates beyond the mesh (the face census's key ranges,
#: 4 B/tet, its bucket offsets and boundary rows; the quality pass's blocks are fixed, 10 MB a kernel thread).
VALIDATE_BYTES_PER_TET = 12
MATERIAL_VOLUME_RTOL = 1e-9
DIVERGENCE_RTOL = 1e-11


@dataclass(frozen=True)
class Check:
    """One named check: whether it passed, the measured value, and what was found."""

    passed: bool
    value: object
    message: str


@dataclass(frozen=True)
class ValidationReport:
    """Validation report of a mesh.

    Attributes
    ----------
    checks : dict[str, Check]
    stats : dict
        ``nodes``, ``tets``, ``volume``, ``quality`` (see :func:`terramesh.check.quality.quality_summary`),
        ``seconds``.
    """

    checks: dict
    stats: dict = field(default_factory=dict)

    @property
    def valid(self) -> bool:
        return all(c.passed for c in self.checks.values())

    def failed(self) -> list[str]:
        return [k for k, c in self.checks.items() if not c.passed]

    def to_dict(self) -> dict:
        q = self.stats.get("quality", {})
        return {
            "valid": self.valid,
            "nodes": self.stats.get("nodes"),
            "tets": self.stats.get("tets"),
            "volume_m3": self.stats.get("volume"),
            "min_dihedral_deg": q.get("min_dihedral_deg"),
            "checks": {k: c.passed for k, c in self.checks.items()},
            "details": {k: {"passed": c.passed, "value": _jsonable(c.value), "message": c.message} for k, c in self.checks.items()},
            "quality": q,
            "quality_per_material": self.stats.get("quality_per_material"),
            "seconds": self.stats.get("seconds"),
        }


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def validate(
    mesh: TetMesh, *, shell=None, grid=None, quality: bool = True, keep_worst: int = 50, material_volumes: dict | None = None
) -> ValidationReport:
    """Run every check on a mesh.

    Parameters
    ----------
    mesh : TetMesh
    shell : Shell, optional
        The shell the mesh should fill; enables ``boundary_equals_shell`` and computes the
        volume identity from the shell's own top surface.
    grid : Grid, optional
        The DEM grid; enables ``top_on_dem``.
    quality : bool
        Compute quality distributions (min dihedral, radius ratio, aspect ratio).
    material_volumes : dict[int, float], optional
        The exact volume of each material between its bounding surfaces (m³); enables
        ``material_volumes``. Meshes of several materials always get ``materials_tagged``
        (every face between two materials recorded and tagged ``horizon_*``) and
        ``materials_closed`` (each material's region bounded by a closed, oriented surface).

    Returns
    -------
    ValidationReport
    """
    t0 = time.perf_counter()
    P, T = mesh.points, mesh.tets
    faces, ftags = mesh.boundary_faces, mesh.face_tags
    several = len(mesh.materials) > 0 and mesh.materials.min() != mesh.materials.max()
    split = bool(mesh.meta.get("split_faults"))
    # The checks on a second thread beside the main line (quality, census): NumPy's sorts,
    # gathers and ufuncs and the kernels let go of the GIL. Those that need neither the
    # quality pass nor the census start at once — the nodes, the top against the DEM, the
    # boundary against the shell and what the outer faces decide alone (their sorted rows and
    # topology, enclosed volume and walls), taking every recorded face for an outer one (so it
    # is, unless the census finds internal ones: then they run again on the outer faces) —
    # and the quality's summary once the quality pass is done. Started after the census they
    # were a single-threaded tail of 0.2-0.45 s at 31 M tets (uniform 513²), the second core
    # idle. A process whose kernels have one thread (TERRAMESH_THREADS=1: a tiled run's
    # workers, one a core) keeps that order: the side thread there would take a core another
    # worker holds. The checks keep their order in the report.
    nodes = functools.partial(_node_checks, P, T, _split_nodes(mesh) if split else None)
    # (faces by the names the mesh gives its tags: a mesh from elsewhere numbers them its own way)
    named = {t: mesh.tag_ids.get(t) for t in STANDARD_TAGS}
    dem = functools.partial(_top_on_dem, P, _tagged(faces, ftags, named["top"]), grid) if grid is not None else None
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="terramesh-check") as side:
        first = {}
        if threads_of_kernels() > 1:
            first["nodes"] = side.submit(nodes)
            first["dem"] = side.submit(dem) if dem is not None else None
            first["shell"] = side.submit(_versus_shell, P, _shell_faces(mesh, faces, ftags), shell) if shell is not None else None
            first["outer"] = side.submit(_outer_checks, P, faces, ftags, named)
        qstats = mesh_quality(P, T, keep_worst, materials=mesh.materials if several else None) if quality else None
        vol, vmin, nonpos = (qstats.volume, qstats.volume_min, qstats.n_nonpositive) if quality else total_volume(P, T)
        summary = functools.partial(_quality_stats, mesh, qstats, several) if quality else None
        if first and summary is not None:
            summary = side.submit(summary).result  # (beside the census)
        checks = {"positive_volumes": Check(nonpos == 0, vmin, f"{nonpos} of {len(T)} tets with volume <= 0 (smallest {vmin:.6g} m³)")}
        checks.update(first["nodes"].result() if first else nodes())
        release_freed_memory()  # (the quality blocks' and hashes' temporaries, before the census's)
        census, on_outer = _census(T, P, faces, ftags, first.get("outer"), named)
        release_freed_memory()  # (its keys and offsets, ~3 B/tet glibc would keep under the checks' own)
        # Recorded faces split into outer ones (a face of one tet) and internal ones (two tets).
        internal = census.query_counts >= 2
        outer_faces, outer_tags = (faces[~internal], ftags[~internal]) if internal.any() else (faces, ftags)  # (no copy without)
        again = bool(internal.any())  # (the guess of the checks started on every recorded face: wrong)
        on_outer = _again(side, on_outer, again, _outer_checks, P, outer_faces, outer_tags, named)
        # Nothing recorded (a format that keeps no tags, a mesh from elsewhere): the boundary's
        # closure and the enclosed volume are read off the census's own boundary;
        # boundary_tagged, the walls and the tags still say what is missing.
        on_outer = side.submit(_untagged_outer, P, census.boundary) if not len(faces) and census.n_boundary else on_outer
        on_census = side.submit(_census_checks, census, on_outer, _euler(T, census.n_faces) if split else 1)
        if shell is not None:
            on_shell = _again(side, first.get("shell"), again, _versus_shell, P, _shell_faces(mesh, outer_faces, outer_tags), shell)
        on_dem = _again(side, first.get("dem"), False, dem) if dem is not None else None
        del census, internal  # (its boundary rows: 32 B a boundary face, held by the census checks until done)
        later = _volume_checks(mesh, on_outer.result(), vol, shell)
        if several or material_volumes:
            vols = qstats.mat_volume if quality and several else None
            later.update(_material_checks(mesh, faces, ftags, material_volumes, vols))
        stats = {
            "nodes": int(len(P)),
            "tets": int(len(T)),
            "volume": vol,
            "boundary_faces": int(len(faces)),
            **(summary() if summary else {}),
        }
        checks.update(on_census.result())
        checks.update(later)
        if shell is not None:
            checks["boundary_equals_shell"] = on_shell.result()
        if on_dem is not None:
            checks["top_on_dem"] = on_dem.result()
    stats["seconds"] = round(time.perf_counter() - t0, 3)
    for k, c in checks.items():
        (log.debug if c.passed else log.warning)("check %s: %s — %s", k, "ok" if c.passed else "FAILED", c.message)
    return ValidationReport(checks, stats)


def _again(side, guess: Future | None, wrong: bool, check, *args) -> Future:
    """``guess`` — a check started before the census on every recorded face — unless that
    guess was ``wrong`` (the census found internal faces) or there is none: then ``check(*args)``
    (on the outer faces alone) submitted beside now."""
    if guess is not None and not wrong:
        return guess
    if guess is not None:
        guess.cancel()
    return side.submit(check, *args)


def _done(value) -> Future:
    """A future already holding ``value``."""
    f = Future()
    f.set_result(value)
    return f


def _census(T: np.ndarray, P: np.ndarray, faces: np.ndarray, tags: np.ndarray, on_outer: Future | None, named: dict):
    """The face census with each recorded face's count in the tets (an internal one, a
    horizon's or a fault's, in two), and the future of :func:`_outer_checks` on every recorded
    face (``on_outer``, or made here when it is needed and there is none).

    When every recorded face has an outer tag the census leaves out their lookup (grouping
    them by node range and finding each in its bucket: ~0.05 s of the main line at 31 M
    tets): its boundary equal to their rows says each is in one tet, exactly. Only when it is
    not (an invalid mesh) is the census taken again with the lookup, for the counts its
    report gives."""
    if not len(tags) or (int(tags.min()) >= min(TAGS) and int(tags.max()) <= max(TAGS)):
        census = face_census(T, len(P), expect=len(faces))
        if on_outer is None:  # (one thread: here, in order)
            on_outer = _done(_outer_checks(P, faces, tags, named))
        if np.array_equal(on_outer.result()["rows"], census.boundary):
            return replace(census, query_counts=np.ones(len(faces), np.int64)), on_outer
    return face_census(T, len(P), query=faces), on_outer


def _node_checks(P: np.ndarray, T: np.ndarray, split: np.ndarray | None = None) -> dict[str, Check]:
    """Unused and coincident nodes; with ``split`` (a mask of the nodes on split fault faces,
    whose copies coincide by design) those are left out of the coincidence check."""
    from terramesh.check._node_kernel import mark_used

    used = np.zeros(len(P), bool)
    mark_used(ids(T), used)
    unused = int(np.count_nonzero(~used))
    dup = _duplicate_nodes(P if split is None else P[~split])
    note = "" if split is None else f" (the {int(split.sum())} nodes of the split faults left out)"
    return {
        "no_unused_nodes": Check(unused == 0, unused, f"{unused} nodes in no tet"),
        "no_duplicate_nodes": Check(dup == 0, dup, f"{dup} nodes share coordinates with another{note}"),
    }


def _split_fault_tags(mesh: TetMesh) -> list[int]:
    """The tag ids of both sides of every split fault (a mesh with ``split_faults``)."""
    ids = [mesh.tag_ids[f.tag] for f in mesh.faults if f.tag in mesh.tag_ids]
    return ids + [
        t for t, name in mesh.tag_names.items() if name.endswith("_pos") and name[:-4] in mesh.tag_ids and mesh.tag_ids[name[:-4]] in ids
    ]


def _split_nodes(mesh: TetMesh) -> np.ndarray:
    """Mask of the nodes on fault faces (both sides) of a mesh with split faults."""
    mask = np.zeros(mesh.n_points, bool)
    mask[mesh.boundary_faces[np.isin(mesh.face_tags, _split_fault_tags(mesh))].ravel()] = True
    return mask


def _shell_faces(mesh: TetMesh, faces: np.ndarray, tags: np.ndarray) -> np.ndarray:
    """Of the outer faces, those the shell should equal: all of them, less the sides of split
    faults (faces of one tet each, but inside the block, not on its shell)."""
    if not mesh.meta.get("split_faults"):
        return faces
    return faces[~np.isin(tags, _split_fault_tags(mesh))]


def _euler(T: np.ndarray, n_faces: int) -> int:
    """The Euler characteristic V - E + F - C of the tet complex (a ball: 1)."""
    e = np.sort(T[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2), axis=1)
    n_edges = len(np.unique(e[:, 0].astype(np.int64) * (int(T.max()) + 1) + e[:, 1]))
    return int(len(np.unique(T)) - n_edges + n_faces - len(T))


def _quality_stats(mesh: TetMesh, qstats, several: bool) -> dict:
    """The report's ``quality`` (with the worst sliver's place when any tet is below 5°) and,
    for several materials, ``quality_per_material``."""
    P, T = mesh.points, mesh.tets
    out = {"quality": quality_summary(qstats, P, T)}
    if out["quality"]["fraction_below_deg"].get("5"):
        # where the worst sliver is and what to change, said with every report
        out["quality"]["sliver"] = sliver_place(mesh, out["quality"])
    if several:
        out["quality_per_material"] = quality_per_material(qstats, P, T, mesh.material_names)
    return out


def _outer_checks(P: np.ndarray, faces: np.ndarray, tags: np.ndarray, named: dict) -> dict:
    """What the outer faces decide alone: ``rows`` (:func:`face_rows`, to compare with the
    census's boundary), ``topology`` (:func:`surface_topology`), ``enclosed`` (their volume,
    m³), ``walls`` (the ``walls_planar`` check) and ``z_bottom`` (m, or None); ``named``:
    each standard tag's id in this mesh (:data:`STANDARD_TAGS` -> id or None)."""
    walls, z_bottom = _walls(P, faces, tags, named)
    topology = surface_topology(faces) if len(faces) else (0, 1, 0)
    return {"rows": face_rows(faces), "topology": topology, "enclosed": enclosed_volume(P, faces), "walls": walls, "z_bottom": z_bottom}


def _untagged_outer(P: np.ndarray, boundary: np.ndarray) -> dict:
    """:func:`_outer_checks` of a mesh that records no faces: ``rows`` empty (none recorded),
    the topology and the enclosed volume those of its boundary (the census's rows, each face
    as its tet sees it)."""
    faces = row_faces(boundary)
    out = _outer_checks(P, faces, np.zeros(len(faces), np.int32), {})
    out["rows"] = np.zeros((0, 4), np.int64)
    return out


def _volume_checks(mesh: TetMesh, outer: dict, vol: float, shell) -> dict[str, Check]:
    """The tets' volume ``vol`` (m³) against the one the outer faces enclose and the exact one
    under the top; the walls (``outer``: :func:`_outer_checks`); the tags named."""
    div = outer["enclosed"]
    msg = f"enclosed {div:.12g} m³ vs tets {vol:.12g} m³"
    return {
        "divergence_theorem": Check(_rel(div, vol) <= DIVERGENCE_RTOL, _rel(div, vol), msg),
        "walls_planar": outer["walls"],
        "volume_identity": _volume_identity(mesh, vol, outer["z_bottom"], shell),
        "tags_named": _tags_named(mesh),
    }


def _census_checks(census, on_outer: Future, euler: int = 1) -> dict[str, Check]:
    """Checks read off the face census: degenerate tets, conformity, misfits, the recorded
    boundary against the faces of one tet, and the boundary's closure: a closed oriented
    surface of Euler characteristic ``2 euler`` (``euler`` that of the volume: 1, a ball,
    unless faults are split, which can leave handles). ``on_outer``: the future of
    :func:`_outer_checks` of the outer faces."""
    outer = on_outer.result()
    checks = {
        "no_degenerate_tets": Check(census.n_degenerate == 0, census.n_degenerate, f"{census.n_degenerate} tets repeat a node"),
        "faces_conform": Check(
            census.n_nonmanifold == 0,
            census.n_nonmanifold,
            f"{census.n_faces} faces: {census.n_boundary} boundary, {census.n_interior} interior, {census.n_nonmanifold} in 3+ tets",
        ),
        "no_misfits": Check(census.n_misfit == 0, census.n_misfit, f"{census.n_misfit} faces shared by two tets on the same side"),
    }
    n_edges, bad, chi = outer["topology"]
    outer = outer["rows"]
    same = np.array_equal(outer, census.boundary)
    if same:
        msg = f"{len(outer)} boundary faces, all recorded, tagged and outward"
    else:
        stray = int(np.count_nonzero(census.query_counts == 0))
        msg = f"{census.n_boundary} boundary faces vs {len(outer)} recorded outer faces ({stray} recorded faces on no tet)"
        flipped = outer.copy()
        flipped[:, 3] ^= 1
        found, mine, theirs = row_view(census.boundary), row_view(outer), row_view(flipped)
        untagged = int(np.count_nonzero(~np.isin(row_view(census.boundary[:, :3]), row_view(outer[:, :3]))))
        inward = int(np.count_nonzero(np.isin(theirs, found) & ~np.isin(mine, found)))
        msg += f": {untagged} untagged, {inward} recorded with inward orientation"
        if not len(outer):
            msg = f"{census.n_boundary} boundary faces, none recorded or tagged (a file that keeps no tags?)"
    checks["boundary_tagged"] = Check(bool(same), int(len(outer)), msg)
    checks["boundary_closed"] = Check(
        bad == 0 and chi == 2 * euler,
        chi,
        f"{n_edges} edges, {bad} not shared by exactly two faces in opposite directions; Euler characteristic {chi} ({2 * euler} expected)",
    )
    return checks


def _volume_identity(mesh: TetMesh, vol: float, z_bottom: float | None, shell) -> Check:
    """Sum of tet volumes against the exact volume under the top surface (the shell's, or the
    mesh's ``top`` faces) down to the flat bottom."""
    if shell is not None:
        top_pts, top_tri = shell.surface.points, shell.surface.triangles
        z_bottom = shell.layering.z_bottom
        src = "shell's top surface"
    else:
        top_tri = _tagged(mesh.boundary_faces, mesh.face_tags, mesh.tag_ids.get("top"))
        top_pts = mesh.points
        src = "mesh's top faces"
    if not len(top_tri) or z_bottom is None:  # (an untagged mesh: nothing to integrate under)
        what = "no faces tagged 'top'" if not len(top_tri) else "no flat bottom"
        return Check(False, float("nan"), f"tets {vol:.15g} m³; the exact volume needs the top faces over a flat bottom, found {what}")
    exact = volume_under(top_pts, top_tri, z_bottom)
    err = _rel(vol, exact)
    return Check(err <= VOLUME_RTOL, err, f"tets {vol:.15g} m³ vs exact {exact:.15g} m³ under the {src} (rel. error {err:.2e})")


def _material_checks(mesh: TetMesh, faces, ftags, expected: dict | None, vol: np.ndarray | None) -> dict[str, Check]:
    """Per material: volume against the exact one, interfaces recorded and tagged, regions closed."""
    T, M = mesh.tets, mesh.materials
    out = {}
    if vol is None:
        vol = np.bincount(M, weights=signed_volumes(mesh.points, T), minlength=int(M.max()) + 1)
    if expected:
        errs = {k: _rel(float(vol[k]), v) for k, v in expected.items()}
        worst = max(errs, key=errs.get)
        name = mesh.material_names.get(worst, str(worst))
        out["material_volumes"] = Check(
            errs[worst] <= MATERIAL_VOLUME_RTOL,
            errs[worst],
            f"{len(errs)} materials, worst '{name}': tets {vol[worst]:.12g} m³ vs exact {expected[worst]:.12g} m³ between "
            f"its bounding surfaces (rel. error {errs[worst]:.2e})",
        )
    # Only faces whose nodes all touch two materials or the outer boundary can bound a material
    # region; the others are interior faces of one material (paired below, or not, alike).
    touch = np.zeros((int(M.max()) + 1, len(mesh.points)), bool)
    touch[np.repeat(M, 4), T.ravel()] = True
    special = touch.sum(axis=0) >= 2
    special[faces.ravel()] = True
    sel = np.flatnonzero(special[T].sum(axis=1) >= 3)  # only these tets have such a face
    F = T[sel][:, TET_FACES].reshape(-1, 3)
    cand = np.flatnonzero(special[F].all(axis=1))
    F, owner = F[cand], M[sel[cand // 4]]
    order, i = pair_faces(F, len(mesh.points))
    F, owner = F[order], owner[order]
    between = i[owner[i] != owner[i + 1]]
    # (a fault face between two materials: a horizon offset across it)
    horizon_ids = [k for k, v in mesh.tag_names.items() if v.startswith("horizon_") or v.startswith("fault_")]
    recorded = faces[np.isin(ftags, horizon_ids)]
    missing = int(np.count_nonzero(~np.isin(row_view(np.sort(F[between], axis=1)), row_view(np.sort(recorded, axis=1)))))
    out["materials_tagged"] = Check(
        missing == 0, missing, f"{len(between)} faces between two materials, {missing} not recorded with a horizon or fault tag"
    )
    # Each material's outer faces (faces not shared with a tet of the same material) close up.
    single = np.ones(len(F), bool)
    same = i[owner[i] == owner[i + 1]]
    single[same] = False
    single[same + 1] = False
    bad = []
    for m in np.unique(M).tolist():
        n_bad = _unbalanced_edges(F[single & (owner == m)])
        if n_bad:
            bad.append(f"{mesh.material_names.get(m, m)}: {n_bad} edges not used equally in both directions")
    out["materials_closed"] = Check(
        not bad, bad, "; ".join(bad) or f"{len(np.unique(M))} material regions, each bounded by a closed, oriented surface"
    )
    return out


def _unbalanced_edges(faces: np.ndarray) -> int:
    """Undirected edges of a triangulated surface not used as often in one direction as in
    the other: 0 for the closed, consistently oriented boundary of a region — also where the
    region touches itself along an edge (4 faces there), which a manifold test would reject."""
    if len(faces) == 0:
        return 0
    e = triangle_edges(faces)
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    key = lo * (int(e.max()) + 1) + hi
    u, inv = np.unique(key, return_inverse=True)
    balance = np.bincount(inv.ravel(), weights=np.where(e[:, 0] < e[:, 1], 1.0, -1.0), minlength=len(u))
    return int(np.count_nonzero(balance))


def _tags_named(mesh: TetMesh) -> Check:
    present = set(np.unique(mesh.face_tags).tolist())
    unnamed = sorted(present - set(mesh.tag_names))
    missing = [t for t in STANDARD_TAGS if mesh.tag_ids.get(t) not in present]
    return Check(not unnamed and not missing, missing, f"unnamed tag ids {unnamed}; missing standard tags {missing}")


def _duplicate_nodes(P: np.ndarray) -> int:
    """Nodes whose coordinates equal another's to 1e-9 of the block size.

    Coordinates are quantised and hashed to one int64 in a compiled pass
    (:func:`._node_kernel.quantised_hashes`) and the hashes sorted; only nodes whose hash
    collides are compared exactly, so a hash collision can never report a false duplicate.
    """
    from terramesh.check._node_kernel import quantised_hashes

    if len(P) < 2:
        return 0
    lo, hi = axis_bounds(P)
    step = 1e-9 * (float(np.max(hi - lo)) or 1.0)
    P = np.ascontiguousarray(P, dtype=np.float64)
    h = np.empty(len(P), np.int64)
    quantised_hashes(P, lo, step, h)
    sort(h)  # (in place; see DESIGN.md, Compiled loops)
    clash = h[1:][h[1:] == h[:-1]]
    if len(clash) == 0:
        return 0
    quantised_hashes(P, lo, step, h)  # (again, in node order: rare, only on a collision)
    sub = np.rint((P[np.isin(h, clash)] - lo) / step).astype(np.int64)
    s = sub[np.lexsort((sub[:, 2], sub[:, 1], sub[:, 0]))]
    return int(np.count_nonzero(np.all(s[1:] == s[:-1], axis=1)))


def _tagged(faces: np.ndarray, tags: np.ndarray, tag: int | None) -> np.ndarray:
    """The faces of tag id ``tag`` (none for None: a name the mesh does not have)."""
    return faces[tags == tag] if tag is not None else faces[:0]


def _walls(P, faces, tags, named: dict):
    """The ``walls_planar`` check and the bottom's z (or None): the faces the mesh names
    ``bottom`` at one z, ``west``/``east`` at one x, ``south``/``north`` at one y (``named``:
    name -> tag id or None)."""
    z_bottom = None
    problems = []
    for name, axis in (("bottom", 2), ("west", 0), ("east", 0), ("south", 1), ("north", 1)):
        f = _tagged(faces, tags, named.get(name))
        if len(f) == 0:
            problems.append(f"no {name} faces")
            continue
        v = P[marked(f, len(P)), axis]
        if v.max() != v.min():
            problems.append(f"{name} spans {v.min():.6g}..{v.max():.6g} on axis {'xyz'[axis]}")
        if name == "bottom":
            z_bottom = float(v.min())
    return Check(not problems, problems, "; ".join(problems) or "bottom flat, walls vertical planes"), z_bottom


def _same_points(P: np.ndarray, at: np.ndarray, more: np.ndarray) -> np.ndarray:
    """A representative for each of the points ``P[at]`` then ``more`` (n, 3) — the index,
    among them, of one with exactly its coordinates — (len(at) + len(more),) int64.

    The coordinates' bit patterns are hashed to one int64 a point (in place, no copies of the
    points: :mod:`._node_kernel`) and the hashes sorted; points are named alike only when their
    hashes match *and* their coordinates are equal (checked), falling back to an exact row
    sort in the (never seen) case of a hash collision between distinct points.
    """
    from terramesh.check import _node_kernel as K

    P, more = (np.ascontiguousarray(a, dtype=np.float64) for a in (P, more))
    at = np.ascontiguousarray(at, dtype=np.int64)
    k = len(at)
    h = np.empty(k + len(more), np.int64)
    K.point_hashes(P, at, h[:k])
    K.point_hashes(more, None, h[k:])
    # Each run of equal hashes in sorted order takes the first of the run as its representative
    # (any member would do, the same for all: any sorting order).
    order = argsort(h, stable=False)  # (h sorted in place)
    rep = np.empty(len(h), np.int64)
    K.run_firsts(h, order, rep)
    if K.rows_differ(P, at, more, rep) == 0:
        return rep
    bits = (np.vstack([P[at], more]) + 0.0).view(np.int64)  # (+0.0: -0.0 -> 0.0)
    _, first, inv = np.unique(bits, axis=0, return_index=True, return_inverse=True)
    return first[inv.ravel()]


def _versus_shell(P, faces, shell) -> Check:
    """Compare boundary faces and shell triangles through shared exact coordinates."""
    used = marked(faces, len(P))
    rep = _same_points(P, used, shell.points)
    idt = np.int32 if len(rep) <= np.iinfo(np.int32).max else np.int64  # (the names: 4 B while they fit)
    remap = np.full(len(P), -1, idt)
    remap[used] = rep[: len(used)]
    a = face_rows(remap[faces])
    b = face_rows(rep[len(used) :].astype(idt)[shell.triangles])
    ok = a.shape == b.shape and np.array_equal(a, b)
    miss = 0 if ok else int((~np.isin(row_view(b), row_view(a))).sum())
    return Check(bool(ok), miss, f"{len(a)} boundary faces vs {len(b)} shell triangles; {miss} shell triangles not on the boundary")


def _top_on_dem(P, top_faces, grid) -> Check:
    ids = marked(top_faces, len(P))
    pts = P[ids]
    structured = len(ids) == grid.z.size
    on_nodes = True
    if structured:
        i = np.minimum(np.searchsorted(grid.x, pts[:, 0]), len(grid.x) - 1)
        j = np.minimum(np.searchsorted(grid.y, pts[:, 1]), len(grid.y) - 1)
        on_nodes = bool(
            np.array_equal(grid.x[i], pts[:, 0])
            and np.array_equal(grid.y[j], pts[:, 1])
            and np.array_equal(grid.z[i, j], pts[:, 2])
            and len(marked(i * len(grid.y) + j, grid.z.size)) == grid.z.size
        )
    if structured and on_nodes:  # every top node is a grid node with its exact elevation
        worst, outside = 0.0, 0
    else:
        dz = np.abs(grid.elevation(pts[:, :2]) - pts[:, 2])
        worst = float(np.nanmax(dz)) if len(dz) else 0.0
        outside = int(np.count_nonzero(np.isnan(dz)))
    passed = outside == 0 and worst <= 1e-6 and on_nodes
    return Check(
        passed,
        worst,
        f"{len(ids)} top nodes, max |z - DEM| {worst:.3g} m, {outside} outside the grid"
        + ("; exactly the grid's nodes" if structured and on_nodes else ""),
    )
