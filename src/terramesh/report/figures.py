"""The report's figures of a mesh (and of an FE result on it).

Figures (matplotlib, Agg backend: no display needed), each a PNG in the report folder:

- ``map.png`` — hillshaded topography of the top surface in the mesh CRS (km), the surface
  triangulation over it (a subset where dense), the block outline, fault traces, a scale bar;
- ``block.png`` — a 3D perspective of the block: top coloured by elevation, the south and
  west walls with their lattice edges;
- ``section.png`` — a vertical cross-section through the mesh along a line (default: east–west
  through the highest point): the cut tets, coloured by material, their edges drawn, and
  where fault surfaces cross it;
- ``quality.png`` — histograms of the min dihedral angle and the radius ratio with the
  thresholds marked, and the worst tets located on a map;
- with an FE result: ``stress_map.png`` (the most compressive surface-parallel stress on
  the top, diverging colours centred on zero) and ``stress_section.png`` (σzz and the von
  Mises stress on the cross-section).

``index.html`` shows them with the run's provenance and the validation table, and
references only files it wrote.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terramesh.check.topology import triangle_edges
from terramesh.errors import InputError
from terramesh.records import TAG_IDS, TetMesh
from terramesh.report.section import section_faults, section_polygons
from terramesh.report.view import PlanView

#: Most triangles drawn over the map before a subset is shown.
MAX_DRAWN = 20_000


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _scale_bar(ax, extent_km: float):
    nice = [1, 2, 5, 10, 20, 50, 100, 200, 500]
    length = max([n for n in nice if n <= extent_km / 4] or [extent_km / 4])
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    x = x0 + 0.05 * (x1 - x0)
    y = y0 + 0.06 * (y1 - y0)
    ax.plot([x, x + length], [y, y], color="k", lw=3, solid_capstyle="butt")
    ax.text(
        x + length / 2,
        y + 0.015 * (y1 - y0),
        f"{length:g} km",
        ha="center",
        va="bottom",
        fontsize=9,
        bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1},
    )


def figure_map(mesh: TetMesh, view: PlanView, path: Path, title: str, section=None) -> Path:
    plt = _plt()
    top = view.top
    used = np.unique(top)
    P = mesh.points
    x, y, Z, shade = view.x, view.y, view.Z, view.shade
    fig, ax = plt.subplots(figsize=(9, 7), constrained_layout=True)
    ext = [x[0], x[-1], y[0], y[-1]]
    im = ax.imshow(Z, extent=ext, origin="lower", cmap="terrain", aspect="equal")
    ax.imshow(shade, extent=ext, origin="lower", cmap="gray", alpha=0.35, aspect="equal")
    sub = top if len(top) <= MAX_DRAWN else top[np.random.default_rng(0).choice(len(top), MAX_DRAWN, replace=False)]
    ax.triplot(P[:, 0] / 1e3, P[:, 1] / 1e3, sub, color="k", lw=0.15, alpha=0.5)
    ax.plot([x[0], x[-1], x[-1], x[0], x[0]], [y[0], y[0], y[-1], y[-1], y[0]], color="k", lw=1.2, label="block")
    for k, seg in enumerate(view.traces.values()):
        segs = seg / 1e3
        ax.plot(segs[:, :, 0].T, segs[:, :, 1].T, color="crimson", lw=1.6)
        if k == 0:
            ax.plot([], [], color="crimson", lw=1.6, label="fault traces")
    if section is not None:  # the cross-section's line, A to B
        (ax_, ay_), (bx_, by_) = (np.asarray(p, float) / 1e3 for p in section)
        ax.plot([ax_, bx_], [ay_, by_], color="navy", lw=1.8, label="cross-section")
        for (px, py), label in (((ax_, ay_), "A"), ((bx_, by_), "B")):
            ax.annotate(label, (px, py), xytext=(4, 4), textcoords="offset points", color="navy", fontsize=10, fontweight="bold")
    fig.colorbar(im, ax=ax, shrink=0.8, label="elevation (m)")
    crs = mesh.crs.to_string() if mesh.crs is not None else "mesh CRS"
    ax.set_xlabel(f"easting (km, {crs})")
    ax.set_ylabel(f"northing (km, {crs})")
    shown = "" if len(sub) == len(top) else f", {len(sub):,} of {len(top):,} triangles drawn"
    ax.set_title(f"{title}: topography and surface mesh ({len(used):,} top nodes{shown})")
    ax.legend(loc="upper right", fontsize=8)
    _scale_bar(ax, x[-1] - x[0])
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_block(mesh: TetMesh, view: PlanView, path: Path, title: str) -> Path:
    plt = _plt()
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    P = mesh.points
    # The top as the plan view's resampling, thinned to ~64 columns (mplot3d draws every quad:
    # 160 columns took 1.7 s on a 9 x 13 DEM), coloured by elevation; the two walls facing the
    # viewer with their lattice edges.
    k = max(1, len(view.x) // 64)
    x, y, Z = view.x[::k], view.y[::k], view.Z[::k, ::k]
    X, Y = np.meshgrid(x, y)
    zmin, zmax = np.nanmin(Z), np.nanmax(Z)
    cmap = plt.get_cmap("terrain")
    norm = plt.Normalize(zmin, zmax)
    fig = plt.figure(figsize=(9, 7), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(
        X, Y, Z / 1e3, facecolors=cmap(norm(np.nan_to_num(Z, nan=zmin))), rstride=1, cstride=1, linewidth=0, antialiased=False, shade=False
    )
    Pk = P / 1e3
    for name, color in (("south", "0.78"), ("east", "0.62")):
        F = mesh.boundary_faces[mesh.face_tags == TAG_IDS[name]]
        if not len(F):  # an untagged mesh: no walls to show
            continue
        ax.add_collection3d(Poly3DCollection(Pk[F], facecolors=color, edgecolors="none", alpha=1.0))
        e = triangle_edges(F)
        ax.add_collection3d(Line3DCollection(Pk[e], colors="k", linewidths=0.2, alpha=0.7))
    lo, hi = Pk.min(axis=0), Pk.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect((hi[0] - lo[0], hi[1] - lo[1], max(hi[2] - lo[2], 0.25 * max(hi[0] - lo[0], hi[1] - lo[1]))))
    ax.view_init(elev=28, azim=-60)
    ax.set_xlabel("easting (km)")
    ax.set_ylabel("northing (km)")
    ax.set_zlabel("z (km)")
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.1, label="elevation (m)")
    ax.set_title(f"{title}: the block ({mesh.n_tets:,} tets; the south and east walls show the lattice)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _draw_faults(ax, mesh, a, b):
    for k, seg in enumerate(section_faults(mesh, a, b).values()):
        ax.plot(seg[:, :, 0].T / 1e3, seg[:, :, 1].T / 1e3, color="crimson", lw=1.4)
        if k == 0:
            ax.plot([], [], color="crimson", lw=1.4, label="faults")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right", fontsize=8)


def _section_axes(ax, mesh, cut, polys, values, cmap, norm, label, fig, length=None):
    from matplotlib.collections import PolyCollection

    verts = polys.copy()
    verts[:, :, 0] /= 1e3
    verts[:, :, 1] /= 1e3
    pc = PolyCollection(verts, array=values, cmap=cmap, norm=norm, edgecolors="k", linewidths=0.15)
    ax.add_collection(pc)
    lo, hi = np.nanmin(verts[:, :, 0]), np.nanmax(verts[:, :, 0])
    if length is not None:  # the section's own endpoints, not the cut tets' extent past them
        lo, hi = max(lo, 0.0), min(hi, length / 1e3)
    ax.set_xlim(lo, hi)
    ax.set_ylim(np.nanmin(verts[:, :, 1]), np.nanmax(verts[:, :, 1]))
    ax.set_xlabel("distance along the section (km)")
    ax.set_ylabel("z (km)")
    fig.colorbar(pc, ax=ax, label=label, shrink=0.9)
    return pc


def _material_colours(plt, mesh: TetMesh):
    """(material ids present, a categorical colour map, its norm): one colour per material,
    the same in every figure."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    ids = np.unique(mesh.materials)
    cmap = ListedColormap(plt.get_cmap("tab10").colors[: max(len(ids), 1)])
    return ids, cmap, BoundaryNorm(np.arange(len(ids) + 1) - 0.5, len(ids))


def figure_section(mesh: TetMesh, path: Path, title: str, a, b) -> Path:
    plt = _plt()

    cut, polys = section_polygons(mesh, a, b)
    if len(cut) == 0:
        raise InputError(f"expected the section line {a.tolist()} -> {b.tolist()} to cross the mesh, found no tet cut")
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    mats = mesh.materials[cut]
    ids, cmap, norm = _material_colours(plt, mesh)
    _section_axes(ax, mesh, cut, polys, np.searchsorted(ids, mats), cmap, norm, "material", fig, float(np.linalg.norm(b - a)))
    cb = fig.axes[-1]
    cb.set_yticks(np.arange(len(ids)), [mesh.material_names.get(int(i), str(i)) for i in ids])
    _draw_faults(ax, mesh, a, b)
    ax.set_title(
        f"{title}: cross-section ({a[0] / 1e3:.1f}, {a[1] / 1e3:.1f}) → ({b[0] / 1e3:.1f}, {b[1] / 1e3:.1f}) km, {len(cut):,} tets cut"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_quality(mesh: TetMesh, view: PlanView, path: Path, title: str) -> Path:
    plt = _plt()
    from terramesh.check.quality import tet_quality

    P, T = mesh.points, mesh.tets
    md, _, rr, _ = tet_quality(P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]], P[T[:, 3]] - P[T[:, 0]])
    md, rr = np.asarray(md, float), np.asarray(rr, float)
    # Fixed margins: constrained layout measured every log-axis tick label, half of the figure's time.
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2))
    fig.subplots_adjust(left=0.05, right=0.985, bottom=0.13, top=0.85, wspace=0.22)
    axs[0].hist(md, bins=90, range=(0, 90), color="steelblue")
    for t, c in ((5, "crimson"), (10, "darkorange"), (15, "goldenrod")):
        axs[0].axvline(t, color=c, ls="--", lw=1, label=f"{t}°: {100 * np.mean(md < t):.2f} % below")
    axs[0].set_xlabel("min dihedral angle (°)")
    axs[0].set_ylabel("tets")
    axs[0].set_yscale("log")
    axs[0].legend(fontsize=8)
    axs[0].set_title(f"min dihedral: min {md.min():.2f}°, 1st pct {np.percentile(md, 1):.2f}°, median {np.median(md):.1f}°", fontsize=10)
    axs[1].hist(rr, bins=100, range=(0, 1), color="seagreen")
    axs[1].axvline(0.1, color="crimson", ls="--", lw=1, label=f"0.1: {100 * np.mean(rr < 0.1):.2f} % below")
    axs[1].set_xlabel("radius ratio (3 r_in / r_out; 1 = regular)")
    axs[1].set_yscale("log")
    axs[1].legend(fontsize=8)
    axs[1].set_title(f"radius ratio: min {rr.min():.3f}, median {np.median(rr):.3f}", fontsize=10)
    x, y, shade = view.x, view.y, view.shade
    axs[2].imshow(shade, extent=[x[0], x[-1], y[0], y[-1]], origin="lower", cmap="gray", aspect="equal")
    worst = np.argsort(md)[:50]
    c = P[T[worst]].mean(axis=1) / 1e3
    sc = axs[2].scatter(c[:, 0], c[:, 1], c=md[worst], cmap="autumn", s=18, edgecolors="k", linewidths=0.3)
    fig.colorbar(sc, ax=axs[2], label="min dihedral of the 50 worst tets (°)", shrink=0.9)
    axs[2].set_xlabel("easting (km)")
    axs[2].set_ylabel("northing (km)")
    axs[2].set_title("where the worst tets are (plan view)", fontsize=10)
    fig.suptitle(f"{title}: element quality ({mesh.n_tets:,} tets)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_stress_map(
    mesh: TetMesh, view: PlanView, path: Path, title: str, surface_min: np.ndarray, azimuth: np.ndarray | None = None
) -> Path:
    """Plan view of the most compressive surface-parallel stress on the top faces and, with
    ``azimuth`` (per node, degrees from north, NaN off the surface), its direction as ticks
    at up to ~600 surface nodes."""
    plt = _plt()
    from matplotlib.colors import CenteredNorm

    top_sel = np.flatnonzero(mesh.face_tags == TAG_IDS["top"])
    if not len(top_sel):
        raise InputError("expected 'top' faces carrying the surface-parallel stress, found none")
    v = surface_min[len(mesh.tets) + top_sel] / 1e6
    F = mesh.boundary_faces[top_sel]
    P = mesh.points
    fig, ax = plt.subplots(figsize=(9, 7), constrained_layout=True)
    norm = CenteredNorm(0.0, halfrange=float(np.nanmax(np.abs(v))) or 1.0)  # diverging, centred on zero
    tp = ax.tripcolor(P[:, 0] / 1e3, P[:, 1] / 1e3, F, facecolors=v, cmap="RdBu_r", norm=norm)
    for seg in view.traces.values():
        ax.plot(seg[:, :, 0].T / 1e3, seg[:, :, 1].T / 1e3, color="k", lw=1.2)
    if azimuth is not None:
        nodes = np.flatnonzero(np.isfinite(azimuth))
        if len(nodes):
            # An even subsample: a grid of cells over the plan, one node per cell.
            span = np.ptp(P[nodes, :2], axis=0) + 1e-9
            cell = float(np.sqrt(span[0] * span[1] / 600.0)) or 1.0
            key = np.floor((P[nodes, :2] - P[nodes, :2].min(axis=0)) / cell).astype(np.int64)
            _, first = np.unique(key[:, 0] * (key[:, 1].max() + 1) + key[:, 1], return_index=True)
            pick = nodes[first]
            az = np.radians(azimuth[pick])
            ax.quiver(
                P[pick, 0] / 1e3,
                P[pick, 1] / 1e3,
                np.sin(az),
                np.cos(az),
                angles="xy",
                pivot="middle",
                headwidth=0,
                headlength=0,
                headaxislength=0,
                scale=45,
                width=0.002,
                color="k",
            )
    ax.set_aspect("equal")
    fig.colorbar(tp, ax=ax, shrink=0.8, label="most compressive surface-parallel stress (MPa; tension > 0); ticks: its direction")
    ax.set_xlabel("easting (km)")
    ax.set_ylabel("northing (km)")
    ax.set_title(f"{title}: surface-parallel stress at the surface nodes")
    _scale_bar(ax, np.ptp(P[:, 0]) / 1e3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_stress_section(
    mesh: TetMesh, path: Path, title: str, a, b, stress6: np.ndarray, von_mises: np.ndarray, minus: tuple | None = None
) -> Path:
    """Two sections: σzz and the von Mises stress — or, with ``minus`` = (reference name,
    stress minus the reference (n, 6)), the mean horizontal stress minus the reference and
    the von Mises stress of the difference (topography's and tectonics' part)."""
    plt = _plt()
    from matplotlib.colors import CenteredNorm, Normalize

    cut, polys = section_polygons(mesh, a, b)
    if minus is not None:
        return _minus_section(plt, mesh, path, title, a, b, cut, polys, *minus)
    szz = stress6[cut, 2] / 1e6
    vm = von_mises[cut] / 1e6
    fig, axs = plt.subplots(2, 1, figsize=(10, 8), constrained_layout=True)
    _section_axes(
        axs[0], mesh, cut, polys, szz, "RdBu_r", CenteredNorm(0.0, halfrange=float(np.abs(szz).max()) or 1.0), "σzz (MPa; tension > 0)", fig
    )
    axs[0].set_title("vertical stress σzz")
    _section_axes(axs[1], mesh, cut, polys, vm, "viridis", Normalize(0, float(vm.max()) or 1.0), "von Mises stress (MPa)", fig)
    axs[1].set_title("deviatoric stress (von Mises equivalent)")
    return _save_sections(plt, fig, axs, mesh, a, b, f"{title}: stresses on the cross-section", path)


def _save_sections(plt, fig, axs, mesh, a, b, suptitle: str, path: Path) -> Path:
    """The faults on each section panel, the title, the file."""
    for ax in axs:
        _draw_faults(ax, mesh, a, b)
    fig.suptitle(suptitle)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _minus_section(plt, mesh, path, title, a, b, cut, polys, name: str, d6: np.ndarray) -> Path:
    from matplotlib.colors import CenteredNorm, Normalize

    d = d6[cut]
    h = 0.5 * (d[:, 0] + d[:, 1]) / 1e6
    mean = d[:, :3].mean(axis=1, keepdims=True)
    dev = d[:, :3] - mean
    vm = np.sqrt(1.5 * ((dev**2).sum(axis=1) + 2 * (d[:, 3:] ** 2).sum(axis=1))) / 1e6
    fig, axs = plt.subplots(2, 1, figsize=(10, 8), constrained_layout=True)
    _section_axes(
        axs[0],
        mesh,
        cut,
        polys,
        h,
        "RdBu_r",
        CenteredNorm(0.0, halfrange=float(np.abs(h).max()) or 1.0),
        f"(σxx + σyy)/2 minus {name} (MPa; tension > 0)",
        fig,
    )
    axs[0].set_title(f"mean horizontal stress minus the {name} reference")
    _section_axes(axs[1], mesh, cut, polys, vm, "viridis", Normalize(0, float(vm.max()) or 1.0), "von Mises of the difference (MPa)", fig)
    axs[1].set_title(f"deviatoric stress beyond the {name} state")
    return _save_sections(plt, fig, axs, mesh, a, b, f"{title}: stress minus the {name} reference on the cross-section", path)


def figure_outcrops(mesh: TetMesh, view: PlanView, path: Path, title: str) -> Path:
    """Plan view of the material under each top face: where each layer crops out."""
    plt = _plt()
    from matplotlib.collections import PolyCollection

    from terramesh.check.topology import face_owners

    top = view.top
    owner, _ = face_owners(mesh.tets, top)
    mats = mesh.materials[owner]
    ids, cmap, norm = _material_colours(plt, mesh)
    fig, ax = plt.subplots(figsize=(9, 6), constrained_layout=True)
    pc = PolyCollection(mesh.points[top][:, :, :2] / 1e3, array=np.searchsorted(ids, mats), cmap=cmap, norm=norm, edgecolors="none")
    ax.add_collection(pc)
    ax.imshow(view.shade, extent=[view.x[0], view.x[-1], view.y[0], view.y[-1]], origin="lower", cmap="gray", alpha=0.35, aspect="equal")
    cb = fig.colorbar(pc, ax=ax, shrink=0.8)
    cb.set_ticks(np.arange(len(ids)), labels=[mesh.material_names.get(int(i), str(i)) for i in ids])
    area = np.bincount(np.searchsorted(ids, mats), minlength=len(ids)) / max(len(top), 1)
    ax.set_xlabel("easting (km)")
    ax.set_ylabel("northing (km)")
    shares = ", ".join(f"{mesh.material_names.get(int(i), i)} {100 * a:.1f} %" for i, a in zip(ids, area, strict=True) if a)
    ax.set_title(f"{title}: the layer at the surface\n(share of the top faces: {shares})", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
