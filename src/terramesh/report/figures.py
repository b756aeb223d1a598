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

import math
from pathlib import Path

import numpy as np

from terramesh.check.topology import triangle_edges
from terramesh.errors import InputError
from terramesh.input.crs import crs_label, wrap_longitudes
from terramesh.records import TetMesh
from terramesh.report.section import section_faults, section_polygons
from terramesh.report.view import PlanView

#: Resolution of every figure (px per inch): set when the figure is made, so saving it does
#: not lay it out again at another one.
DPI = 110


def _subplots(plt, size, margins, rows: int = 1):
    """A figure of ``size`` inches with fixed ``margins`` (left, right, bottom, top, as
    fractions): constrained layout measured every tick label, and was half of a figure's time."""
    fig, ax = plt.subplots(rows, 1, figsize=size, dpi=DPI)
    left, right, bottom, top = margins
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top, hspace=0.35)
    return fig, ax


def _save(plt, fig, path: Path) -> None:
    """The PNG, with light compression (zlib level 1: a third of the time, files ~10 % larger)."""
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})
    plt.close(fig)


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def scale_bar_km(extent_km: float) -> float:
    """The longest round length (1, 2 or 5 times a power of ten, km) within a quarter of
    ``extent_km``: a bar of '0.5 km' on a 2.3 km block, not of '0.5925 km'."""
    quarter = extent_km / 4
    if not quarter > 0:
        return extent_km
    decade = 10.0 ** math.floor(math.log10(quarter))
    return max(n * decade for n in (1, 2, 5) if n * decade <= quarter * (1 + 1e-12))


def _scale_bar(ax, extent_km: float):
    length = scale_bar_km(extent_km)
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


def land_colours(plt, zmin: float, zmax: float):
    """(colour map, norm) for elevations: greens to browns to white for land only (the full
    ``terrain`` map paints low land blue, and valleys read as water); with bathymetry, blues
    below sea level and the land colours above it."""
    from matplotlib.colors import LinearSegmentedColormap, Normalize, TwoSlopeNorm

    terrain = plt.get_cmap("terrain")
    land = LinearSegmentedColormap.from_list("land", terrain(np.linspace(0.25, 1.0, 192)))
    if zmin >= 0.0 or zmax <= 0.0:
        return land, Normalize(zmin, zmax if zmax > zmin else zmin + 1.0)
    # (the norm puts sea level at the middle of the map: blues below it, land colours above)
    sea = terrain(np.linspace(0.0, 0.15, 128))
    both = LinearSegmentedColormap.from_list("sea_land", np.vstack([sea, land(np.linspace(0, 1, 128))]))
    return both, TwoSlopeNorm(0.0, zmin, zmax)


def stress_colours(values: np.ndarray):
    """(colour map name, norm) for a stress (MPa, tension > 0): diverging and centred on zero
    only when the values change sign; one-signed values get a sequential map (blues for
    compression, reds for tension) over their own range."""
    from matplotlib.colors import CenteredNorm, Normalize

    lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
    if lo < 0.0 < hi:
        return "RdBu_r", CenteredNorm(0.0, halfrange=max(-lo, hi))
    if hi <= 0.0:
        return "Blues_r", Normalize(lo, hi if hi > lo else lo + 1e-9)
    return "Reds", Normalize(lo, hi if hi > lo else lo + 1e-9)


def _nice(v: float) -> float:
    """The nice number (1, 1.5, 2, 2.5, 3, 4, 5 x 10^k) nearest ``v`` from below."""
    e = 10.0 ** np.floor(np.log10(v))
    return float(max(m * e for m in (1, 1.5, 2, 2.5, 3, 4, 5, 10) if m * e <= v * (1 + 1e-9)))


def _graticule(ax, mesh: TetMesh, x, y) -> bool:
    """Longitude and latitude lines, labelled, over a plan view in km of the mesh CRS (False
    when the mesh has no CRS)."""
    if mesh.crs is None:
        return False
    from pyproj import Transformer

    X, Y = np.meshgrid(np.linspace(x[0], x[-1], 48), np.linspace(y[0], y[-1], 48))
    lon, lat = Transformer.from_crs(mesh.crs, "EPSG:4326", always_xy=True).transform(X * 1e3, Y * 1e3)
    lon = wrap_longitudes(lon, float(lon[24, 24]))  # (continuous across the antimeridian: its lines drawn once, in place)
    for field, suffix in ((lon, ("°E", "°W")), (lat, ("°N", "°S"))):
        span = float(np.ptp(field))
        step = next((s for s in (0.01, 0.02, 0.05, 0.1, 0.2, 0.25, 0.5, 1, 2, 5, 10) if span / s <= 6), 10)
        levels = np.arange(np.ceil(field.min() / step), np.floor(field.max() / step) + 1) * step
        if not len(levels):
            continue
        cs = ax.contour(X, Y, field, levels=levels, colors="0.25", linewidths=0.5, linestyles=":")
        digits = max(0, int(-np.floor(np.log10(step) + 1e-9)))
        ax.clabel(cs, fmt=lambda v, d=digits, sf=suffix, east=field is lon: _degrees(v, d, sf, east), fontsize=7, inline=True)
    return True


def _degrees(v: float, digits: int, suffix: tuple, longitude: bool) -> str:
    """A graticule label: ``38.5°N``; a longitude taken into -180..180 first (200°E is 160°W,
    and 180° has no side)."""
    if longitude:
        v = float(wrap_longitudes(np.asarray(v), 0.0))
        if round(abs(v), digits) == 180.0:
            return f"{180:.{digits}f}°"
    return f"{abs(v):.{digits}f}{suffix[0] if v >= 0 else suffix[1]}"


def _edges_legible(P: np.ndarray, top: np.ndarray, px_per_km: float) -> bool:
    """Whether every top edge can be drawn and still be seen: the median edge at least 3 px."""
    e = np.linalg.norm(P[top[:, 1], :2] - P[top[:, 0], :2], axis=1)
    return float(np.median(e)) / 1e3 * px_per_km >= 3.0


def _zoom_window(P: np.ndarray, top: np.ndarray, centre: np.ndarray, cells: int = 24) -> tuple:
    """(x0, x1, y0, y1) km: a square about ``cells`` median top edges wide around ``centre`` (m),
    inside the plan."""
    e = float(np.median(np.linalg.norm(P[top[:, 1], :2] - P[top[:, 0], :2], axis=1)))
    half = 0.5 * cells * e
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    c = np.clip(centre[:2], lo + half, hi - half) if np.all(hi - lo > 2 * half) else (lo + hi) / 2
    return (c[0] - half) / 1e3, (c[0] + half) / 1e3, (c[1] - half) / 1e3, (c[1] + half) / 1e3


def _fault_labels(ax, traces: dict) -> None:
    """Each fault's name beside the middle of its trace."""
    for name, seg in traces.items():
        if not len(seg):
            continue
        mid = seg[len(seg) // 2].mean(axis=0) / 1e3
        ax.annotate(
            name.removeprefix("fault_"), mid, xytext=(5, 5), textcoords="offset points", fontsize=7, color="crimson",
            bbox={"facecolor": "white", "alpha": 0.6, "edgecolor": "none", "pad": 0.5},
        )  # fmt: skip


def _edge_inset(ax, P: np.ndarray, top: np.ndarray, Z: np.ndarray, ext: list, cmap, norm) -> None:
    """An inset of the map with every top edge of a window around the peak, marked on the map."""
    peak = P[top.ravel()[np.argmax(P[top.ravel(), 2])]]
    x0, x1, y0, y1 = _zoom_window(P, top, peak)
    q = P[top, :2] / 1e3
    keep = top[np.all((q[..., 0] >= x0 - 1e-9) & (q[..., 0] <= x1 + 1e-9) & (q[..., 1] >= y0 - 1e-9) & (q[..., 1] <= y1 + 1e-9), axis=1)]
    ins = ax.inset_axes([0.02, 0.6, 0.38, 0.38])
    ins.imshow(Z, extent=ext, origin="lower", cmap=cmap, norm=norm, aspect="equal")
    ins.triplot(P[:, 0] / 1e3, P[:, 1] / 1e3, keep, color="k", lw=0.4)
    ins.set_xlim(x0, x1)
    ins.set_ylim(y0, y1)
    ins.set_xticks([])
    ins.set_yticks([])
    ins.set_title("every edge, around the peak", fontsize=7, y=1.0)
    ax.indicate_inset_zoom(ins, edgecolor="k")


def figure_map(mesh: TetMesh, view: PlanView, path: Path, title: str, section=None) -> Path:
    plt = _plt()
    top = view.top
    used = np.unique(top)
    P = mesh.points
    x, y, Z, shade = view.x, view.y, view.Z, view.shade
    fig, ax = _subplots(plt, (9, 7), (0.09, 0.99, 0.08, 0.9))
    ext = [x[0], x[-1], y[0], y[-1]]
    cmap, norm = land_colours(plt, float(np.nanmin(Z)), float(np.nanmax(Z)))
    im = ax.imshow(Z, extent=ext, origin="lower", cmap=cmap, norm=norm, aspect="equal")
    ax.imshow(shade, extent=ext, origin="lower", cmap="gray", alpha=0.35, aspect="equal")
    # Every edge where it can be seen; where it cannot (a dense surface at this scale), every
    # edge of a zoomed window in an inset, the window marked on the map.
    px_per_km = 0.75 * 9 * 110 / max(x[-1] - x[0], (y[-1] - y[0]) * 9 / 7, 1e-9)
    legible = _edges_legible(P, top, px_per_km)
    if legible:
        ax.triplot(P[:, 0] / 1e3, P[:, 1] / 1e3, top, color="k", lw=0.15, alpha=0.5)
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
    _fault_labels(ax, view.traces)
    graticule = _graticule(ax, mesh, x, y)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    if not legible:
        _edge_inset(ax, P, top, Z, ext, cmap, norm)
    fig.colorbar(im, ax=ax, shrink=0.8, label="elevation (m)")
    crs = crs_label(mesh.crs) if mesh.crs is not None else "mesh CRS"
    ax.set_xlabel(f"easting (km, {crs})" + ("; dotted: longitude / latitude" if graticule else ""))
    ax.set_ylabel(f"northing (km, {crs})")
    shown = "every edge drawn" if legible else "edges too dense to draw at this scale: every edge in the inset"
    ax.set_title(f"{title}: topography and surface mesh\n({len(used):,} top nodes, {len(top):,} triangles; {shown})", fontsize=11, y=1.0)
    ax.legend(loc="upper right", fontsize=8)
    _scale_bar(ax, x[-1] - x[0])
    _save(plt, fig, path)
    return path


def figure_block(mesh: TetMesh, view: PlanView, path: Path, title: str, exaggeration: float | None = None) -> Path:
    """The block in 3D; ``exaggeration`` (default: what makes the block at least a quarter as
    tall as it is wide) is stated in the title."""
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
    cmap, norm = land_colours(plt, float(zmin), float(zmax))
    fig = plt.figure(figsize=(9, 7), dpi=DPI)
    ax = fig.add_subplot(projection="3d")
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.02, top=0.92)
    # The top as one collection of quads with an (n, 4) RGBA array: plot_surface converted its
    # colours one by one (a third of the figure's time).
    Zk = np.nan_to_num(Z, nan=zmin) / 1e3
    corners = [
        (slice(None, -1), slice(None, -1)),
        (slice(None, -1), slice(1, None)),
        (slice(1, None), slice(1, None)),
        (slice(1, None), slice(None, -1)),
    ]
    quads = np.stack([np.stack([X[c], Y[c], Zk[c]], axis=-1).reshape(-1, 3) for c in corners], axis=1)
    centre = 0.25 * (Z[:-1, :-1] + Z[1:, :-1] + Z[:-1, 1:] + Z[1:, 1:])
    colours = cmap(norm(np.nan_to_num(centre, nan=zmin))).reshape(-1, 4)
    ax.add_collection3d(Poly3DCollection(quads, facecolors=colours, edgecolors="none", linewidths=0))
    Pk = P / 1e3
    for name, color in (("south", "0.78"), ("east", "0.62")):
        F = mesh.boundary_faces[mesh.face_tags == mesh.tag_ids.get(name, -1)]  # (by name: a mesh from elsewhere numbers its own)
        if not len(F):  # an untagged mesh: no walls to show
            continue
        ax.add_collection3d(Poly3DCollection(Pk[F], facecolors=color, edgecolors="none", alpha=1.0))
        e = triangle_edges(F)
        ax.add_collection3d(Line3DCollection(Pk[e], colors="k", linewidths=0.2, alpha=0.7))
    faults = [t for t, n in mesh.tag_names.items() if n.startswith("fault_")]
    if faults:  # the fault surfaces inside the block
        F = mesh.boundary_faces[np.isin(mesh.face_tags, faults)]
        ax.add_collection3d(Poly3DCollection(Pk[F], facecolors="crimson", edgecolors="none", alpha=0.45))
        ax.plot([], [], color="crimson", lw=4, alpha=0.45, label="faults")
        ax.legend(loc="upper left", fontsize=8)
    lo, hi = Pk.min(axis=0), Pk.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    width, depth = max(hi[0] - lo[0], hi[1] - lo[1]), max(hi[2] - lo[2], 1e-9)
    ve = float(exaggeration) if exaggeration else block_exaggeration(width / depth)
    ax.set_box_aspect((hi[0] - lo[0], hi[1] - lo[1], ve * depth))
    ax.view_init(elev=28, azim=-60)
    ax.set_xlabel("easting (km)")
    ax.set_ylabel("northing (km)")
    ax.set_zlabel("z (km)")
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.1, label="elevation (m)")
    # (a figure title: an axes title sits inside a 3D axes' box and the block can cover it)
    fig.suptitle(f"{title}: the block ({mesh.n_tets:,} tets), vertical exaggeration ×{ve:.3g}\nthe south and east walls show the lattice")
    _save(plt, fig, path)
    return path


def _draw_faults(ax, mesh, a, b):
    for k, seg in enumerate(section_faults(mesh, a, b).values()):
        ax.plot(seg[:, :, 0].T / 1e3, seg[:, :, 1].T / 1e3, color="crimson", lw=1.4)
        if k == 0:
            ax.plot([], [], color="crimson", lw=1.4, label="faults")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right", fontsize=8)


def block_exaggeration(ratio: float) -> float:
    """The 3D block's default vertical exaggeration for a block ``ratio`` times as wide as it
    is deep: none for 1..4; a flat block stretched to a quarter of its width, a block deeper
    than wide shrunk to a cube (an exaggeration below 1, stated as such)."""
    return ratio / 4.0 if ratio > 4.0 else (_nice(ratio) if ratio < 1.0 else 1.0)


def section_exaggeration(polys: np.ndarray, length: float, exaggeration: float | None) -> float:
    """The vertical exaggeration of a section ``length`` km long whose cut polygons are
    ``polys`` (z in m): the user's, or the nice number that makes the
    section about 0.4 as tall as it is long on the page (below 1 for a section shorter than
    the block is deep), 1 where that is within 1..2.5."""
    if exaggeration:
        return float(exaggeration)
    depth = float(np.nanmax(polys[:, :, 1]) - np.nanmin(polys[:, :, 1])) / 1e3 or 1.0  # (km, as ``length``)
    v = 0.4 * length / depth
    return 1.0 if 1.0 <= v < 2.5 else _nice(v)


def _section_axes(ax, mesh, cut, polys, values, cmap, norm, label, fig, length=None, ve=1.0, colorbar=True):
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
    ax.set_aspect(ve)
    ax.set_xlabel("distance along the section (km)")
    ax.set_ylabel(f"z (km), vertical exaggeration ×{ve:g}")
    if colorbar:
        fig.colorbar(pc, ax=ax, label=label, shrink=0.9)
    return pc


def _material_colours(plt, mesh: TetMesh):
    """(material ids present, a categorical colour map, its norm): one colour per material,
    the same in every figure."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    ids = np.unique(mesh.materials)
    cmap = ListedColormap(plt.get_cmap("tab10").colors[: max(len(ids), 1)])
    return ids, cmap, BoundaryNorm(np.arange(len(ids) + 1) - 0.5, len(ids))


def figure_section(mesh: TetMesh, path: Path, title: str, a, b, exaggeration: float | None = None) -> Path:
    plt = _plt()

    cut, polys = section_polygons(mesh, a, b)
    if len(cut) == 0:
        raise InputError(f"expected the section line {a.tolist()} -> {b.tolist()} to cross the mesh, found no tet cut")
    fig, ax = _subplots(plt, (10, 4.5), (0.07, 0.99, 0.12, 0.9))
    mats = mesh.materials[cut]
    ids, cmap, norm = _material_colours(plt, mesh)
    length = float(np.linalg.norm(b - a))
    ve = section_exaggeration(polys, length / 1e3, exaggeration)
    _section_axes(ax, mesh, cut, polys, np.searchsorted(ids, mats), cmap, norm, "material", fig, length, ve, colorbar=len(ids) > 1)
    if len(ids) > 1:
        fig.axes[-1].set_yticks(np.arange(len(ids)), [mesh.material_names.get(int(i), str(i)) for i in ids])
    one = "" if len(ids) > 1 else f"; one material: {mesh.material_names.get(int(ids[0]), str(ids[0]))}"
    _draw_faults(ax, mesh, a, b)
    ax.set_title(
        f"{title}: cross-section A ({a[0] / 1e3:.1f}, {a[1] / 1e3:.1f}) → B ({b[0] / 1e3:.1f}, {b[1] / 1e3:.1f}) km, "
        f"{len(cut):,} tets cut{one}",
        fontsize=10,
        y=1.0,
    )
    _save(plt, fig, path)
    return path


def figure_quality(mesh: TetMesh, view: PlanView, path: Path, title: str, quality: dict | None = None) -> Path:
    """Histograms of the min dihedral and the radius ratio, and where the worst tets are —
    from the validation's quality summary ``quality`` (its histograms and worst tets: nothing
    is measured again), computed here when not given."""
    plt = _plt()
    if quality is None or "histograms" not in quality:
        from terramesh.check.quality import mesh_quality, quality_summary

        quality = quality_summary(mesh_quality(mesh.points, mesh.tets, keep=50), mesh.points, mesh.tets)
    hd, hr = quality["histograms"]["min_dihedral_deg"], quality["histograms"]["radius_ratio"]
    n = max(int(np.sum(hd["counts"])), 1)
    # Fixed margins: constrained layout measured every log-axis tick label, half of the figure's time.
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2), dpi=DPI)
    fig.subplots_adjust(left=0.05, right=0.985, bottom=0.13, top=0.85, wspace=0.22)
    # (stairs: one artist, where hist drew a bar per bin and was a third of the figure's time)
    axs[0].stairs(hd["counts"], hd["edges"], fill=True, color="steelblue")
    below = quality["fraction_below_deg"]
    for t, c in ((5, "crimson"), (10, "darkorange"), (15, "goldenrod")):
        axs[0].axvline(t, color=c, ls="--", lw=1, label=f"{t}°: {100 * below[f'{t:g}']:.2f} % below")
    axs[0].set_xlim(0, 90)
    axs[0].set_xlabel("min dihedral angle (°)")
    axs[0].set_ylabel("tets")
    axs[0].set_yscale("log")
    axs[0].legend(fontsize=8)
    axs[0].set_title(
        f"min dihedral: min {quality['min_dihedral_deg']:.2f}°, 1st pct {quality['min_dihedral_p1_deg']:.2f}°, "
        f"median {quality['min_dihedral_median_deg']:.1f}°",
        fontsize=10,
        y=1.0,
    )
    axs[1].stairs(hr["counts"], hr["edges"], fill=True, color="seagreen")
    edges = np.asarray(hr["edges"])
    low = float(np.sum(np.asarray(hr["counts"])[edges[1:] <= 0.1 + 1e-9])) / n
    axs[1].axvline(0.1, color="crimson", ls="--", lw=1, label=f"0.1: {100 * low:.2f} % below")
    axs[1].set_xlim(0, 1)
    axs[1].set_xlabel("radius ratio (3 r_in / r_out; 1 = regular)")
    axs[1].set_yscale("log")
    axs[1].legend(fontsize=8)
    axs[1].set_title(
        f"radius ratio: min {quality['radius_ratio_min']:.3f}, median {quality['radius_ratio_median']:.3f}", fontsize=10, y=1.0
    )
    x, y, shade = view.x, view.y, view.shade
    axs[2].imshow(shade, extent=[x[0], x[-1], y[0], y[-1]], origin="lower", cmap="gray", aspect="equal")
    worst = quality["worst"]
    c = np.array([w["centroid"] for w in worst], float).reshape(-1, 3) / 1e3
    sc = axs[2].scatter(c[:, 0], c[:, 1], c=[w["min_dihedral_deg"] for w in worst], cmap="autumn", s=18, edgecolors="k", linewidths=0.3)
    fig.colorbar(sc, ax=axs[2], label=f"min dihedral of the {len(worst)} worst tets (°)", shrink=0.9)
    axs[2].set_xlabel("easting (km)")
    axs[2].set_ylabel("northing (km)")
    axs[2].set_title("where the worst tets are (plan view)", fontsize=10, y=1.0)
    fig.suptitle(f"{title}: element quality ({mesh.n_tets:,} tets)")
    _save(plt, fig, path)
    return path


def figure_stress_map(
    mesh: TetMesh, view: PlanView, path: Path, title: str, surface_min: np.ndarray, azimuth: np.ndarray | None = None
) -> Path:
    """Plan view of the most compressive surface-parallel stress on the top faces and, with
    ``azimuth`` (per node, degrees from north, NaN off the surface), its direction as ticks
    at up to ~600 surface nodes."""
    plt = _plt()
    top_sel = np.flatnonzero(mesh.face_tags == mesh.tag_ids.get("top", -1))
    if not len(top_sel):
        raise InputError("expected 'top' faces carrying the surface-parallel stress, found none")
    v = surface_min[top_sel] / 1e6
    F = mesh.boundary_faces[top_sel]
    P = mesh.points
    fig, ax = _subplots(plt, (9, 7), (0.09, 0.99, 0.08, 0.93))
    cmap, norm = stress_colours(v)
    tp = ax.tripcolor(P[:, 0] / 1e3, P[:, 1] / 1e3, F, facecolors=v, cmap=cmap, norm=norm)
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
    ax.set_title(f"{title}: surface-parallel stress at the surface nodes", y=1.0)
    _scale_bar(ax, np.ptp(P[:, 0]) / 1e3)
    _save(plt, fig, path)
    return path


def figure_stress_section(
    mesh: TetMesh,
    path: Path,
    title: str,
    a,
    b,
    stress6: np.ndarray,
    von_mises: np.ndarray,
    minus: tuple | None = None,
    exaggeration: float | None = None,
) -> Path:
    """Two sections: σzz and the von Mises stress — or, with ``minus`` = (reference name,
    stress minus the reference (n, 6)), the mean horizontal stress minus the reference and
    the von Mises stress of the difference (topography's and tectonics' part)."""
    plt = _plt()
    from matplotlib.colors import Normalize

    cut, polys = section_polygons(mesh, a, b)
    length = float(np.linalg.norm(np.asarray(b, float) - np.asarray(a, float)))
    ve = section_exaggeration(polys, length / 1e3, exaggeration)
    if minus is not None:
        return _minus_section(plt, mesh, path, title, a, b, cut, polys, *minus, ve=ve, length=length)
    szz = stress6[cut, 2] / 1e6
    vm = von_mises[cut] / 1e6
    fig, axs = _subplots(plt, (10, 8), (0.07, 0.99, 0.07, 0.91), 2)
    _section_axes(axs[0], mesh, cut, polys, szz, *stress_colours(szz), "σzz (MPa; tension > 0)", fig, length, ve)
    axs[0].set_title("vertical stress σzz", y=1.0)
    _section_axes(axs[1], mesh, cut, polys, vm, "viridis", Normalize(0, float(vm.max()) or 1.0), "von Mises stress (MPa)", fig, length, ve)
    axs[1].set_title("deviatoric stress (von Mises equivalent)", y=1.0)
    return _save_sections(plt, fig, axs, mesh, a, b, f"{title}: stresses on the cross-section", path)


def _save_sections(plt, fig, axs, mesh, a, b, suptitle: str, path: Path) -> Path:
    """The faults on each section panel, the title, the file."""
    for ax in axs:
        _draw_faults(ax, mesh, a, b)
    fig.suptitle(suptitle)
    _save(plt, fig, path)
    return path


def _minus_section(plt, mesh, path, title, a, b, cut, polys, name: str, d6: np.ndarray, *, ve: float, length: float) -> Path:
    from matplotlib.colors import Normalize

    d = d6[cut]
    h = 0.5 * (d[:, 0] + d[:, 1]) / 1e6
    mean = d[:, :3].mean(axis=1, keepdims=True)
    dev = d[:, :3] - mean
    vm = np.sqrt(1.5 * ((dev**2).sum(axis=1) + 2 * (d[:, 3:] ** 2).sum(axis=1))) / 1e6
    fig, axs = _subplots(plt, (10, 8), (0.07, 0.99, 0.07, 0.91), 2)
    _section_axes(axs[0], mesh, cut, polys, h, *stress_colours(h), f"(σxx + σyy)/2 minus {name} (MPa; tension > 0)", fig, length, ve)
    axs[0].set_title(f"mean horizontal stress minus the {name} reference", y=1.0)
    _section_axes(
        axs[1], mesh, cut, polys, vm, "viridis", Normalize(0, float(vm.max()) or 1.0), "von Mises of the difference (MPa)", fig, length, ve
    )
    axs[1].set_title(f"deviatoric stress beyond the {name} state", y=1.0)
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
    fig, ax = _subplots(plt, (9, 6), (0.09, 0.99, 0.08, 0.9))
    pc = PolyCollection(mesh.points[top][:, :, :2] / 1e3, array=np.searchsorted(ids, mats), cmap=cmap, norm=norm, edgecolors="none")
    ax.add_collection(pc)
    ax.imshow(view.shade, extent=[view.x[0], view.x[-1], view.y[0], view.y[-1]], origin="lower", cmap="gray", alpha=0.35, aspect="equal")
    cb = fig.colorbar(pc, ax=ax, shrink=0.8)
    cb.set_ticks(np.arange(len(ids)), labels=[mesh.material_names.get(int(i), str(i)) for i in ids])
    area = np.bincount(np.searchsorted(ids, mats), minlength=len(ids)) / max(len(top), 1)
    ax.set_xlabel("easting (km)")
    ax.set_ylabel("northing (km)")
    shares = ", ".join(f"{mesh.material_names.get(int(i), i)} {100 * a:.1f} %" for i, a in zip(ids, area, strict=True) if a)
    ax.set_title(f"{title}: the layer at the surface\n(share of the top faces: {shares})", fontsize=10, y=1.0)
    _save(plt, fig, path)
    return path
