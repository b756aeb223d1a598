"""Human-readable one-screen summaries (the CLI prints them; the library never prints)."""

from __future__ import annotations

import os


def _fmt_bytes(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n}"


def sliver_lines(report) -> list[str]:
    """The warning for tets below 5° — how many, the worst one's place and what to change —
    whichever lattice made them (said, never hidden behind VALID)."""
    from terramesh.check.quality import place_text

    q = report.stats.get("quality") or {}
    below = (q.get("fraction_below_deg") or {}).get("5", 0.0)
    if not below:
        return []
    line = f"  warning    {below * report.stats['tets']:,.0f} tets ({100 * below:.3f} %) below 5° — slivers an FE solver may resent"
    return [line] + ([f"             {place_text(q['sliver'])}"] if q.get("sliver") else [])


def report_lines(report) -> list[str]:
    d = report.to_dict()
    q = d.get("quality") or {}
    lines = [f"  {'check':<24} result   details"]
    for name, c in d["details"].items():
        lines.append(f"  {name:<24} {'ok    ' if c['passed'] else 'FAILED'}   {c['message']}")
    if q:
        lines.append(
            f"  quality: min dihedral {q['min_dihedral_deg']:.2f}°, 1st pct {q['min_dihedral_p1_deg']:.2f}°, "
            f"median {q['min_dihedral_median_deg']:.2f}°, <10°: {100 * q['fraction_below_deg']['10']:.2f} %, "
            f"radius ratio min {q['radius_ratio_min']:.3f} / median {q['radius_ratio_median']:.3f}, "
            f"aspect max {q['aspect_ratio_max']:.1f}"
        )
        if q.get("worst"):
            w = q["worst"][0]
            lines.append(
                f"  worst tet {w['tet']}: {w['min_dihedral_deg']:.2f}° at "
                f"({w['centroid'][0]:.1f}, {w['centroid'][1]:.1f}, {w['centroid'][2]:.1f}) m"
            )
    return lines


def _geology_lines(res) -> list[str]:
    g, m = res.geology, res.mesh
    lat = m.lattice.info
    if "sublayers" in lat:  # uniform: sub-layers per layer
        sub = "(sub-layers): " + ", ".join(f"{n} ({k})" for n, k in zip(g.names, lat["sublayers"], strict=True))
    else:  # graded: each horizon on its level's nodes; hybrid: column levels, then gmsh's surfaces
        misfit = lat["horizon_misfit_m"]
        sub = "(max misfit of the represented horizon): " + ", ".join(
            f"{n} {misfit[n]:.0f} m" if misfit[n] >= 10 else f"{n} {misfit[n]:.2g} m" for n in g.names[:-1]
        )
        if "column_horizons" in lat:
            cols = lat["column_horizons"]
            sub += f"; on the column levels: {', '.join(cols) or 'none'}, the others surfaces of the unstructured zone"
    out = [
        f"  geology    {g.n_layers} layers {sub}; {lat['merged_nodes']:,} nodes merged where layers "
        f"are absent or thinner than {g.min_thickness:g} m"
    ]
    if g.dropped:
        out.append(f"  dropped    {', '.join(g.dropped)} (under the block bottom)")
    q = (res.report.stats.get("quality_per_material") if res.report is not None else None) or {}
    if q:
        worst = min(q, key=lambda k: q[k]["min_dihedral_deg"])
        w = q[worst]
        out.append(
            f"  thin       worst tet in '{worst}': {w['min_dihedral_deg']:.2f}° at z {w['worst_z_m']:.0f} m; "
            + ", ".join(f"{k} {v['min_dihedral_deg']:.2f}°" for k, v in q.items())
        )
    return out


def _layers_line(m, lay) -> str:
    kind, lat = m.lattice.kind, m.lattice.info
    if kind == "hybrid":
        n = lat["surface_layers"]
        return (
            f"  layers     {n} column layer{'s' if n != 1 else ''} to {lat['z_interface']:.0f} m, then an unstructured "
            f"zone ({lat['lower_tets']:,} tets) coarsening {lat['growth']:g} m/m with depth"
        )
    if kind == "graded":
        d, lv = lat["depths"], lat["levels"]
        return (
            f"  layers     {len(d) - 1} on {max(lv) + 1} levels (graded: spacing doubles at each of "
            f"{max(lv)} transitions; {sum(lat['transition_cells'])} transition cells)"
        )
    return (
        f"  layers     {lay.n_layers} (first {lay.depths[1]:.1f} m, last {lay.depths[-1] - lay.depths[-2]:.1f} m, "
        f"flat below {lay.flatten_depth:.0f} m)"
    )


def refinement_saving(res) -> dict:
    """Nodes of the adaptive mesh against a uniformly fine one (the near-fault size everywhere)."""
    g, sm = res.grid, res.surface.meta
    fs = sm["fault_size"]
    fine_surface = (int(round((g.x[-1] - g.x[0]) / fs)) + 1) * (int(round((g.y[-1] - g.y[0]) / fs)) + 1)
    # The uniformly fine mesh: the uniform column lattice of the run's layering on that grid.
    columns = res.layering.n_layers + 1
    return {
        "surface_nodes": len(res.surface.points),
        "uniform_surface_nodes": fine_surface,
        "nodes": res.mesh.n_points,
        "uniform_nodes": int(round(fine_surface * columns)),
        "saved_fraction": 1 - len(res.surface.points) / fine_surface,
    }


def fault_lines(res) -> list[str]:
    if not res.faults:
        return []
    m = res.mesh
    ids = m.tag_ids
    faces = ", ".join(f"{f.name} ({int((m.face_tags == ids[f.tag]).sum()):,} faces)" for f in m.faults)
    sm = res.surface.meta
    r = refinement_saving(res)
    return [
        f"  faults     {len(res.faults)}: {faces}",
        f"  surface    adaptive: {r['surface_nodes']:,} nodes, min angle {sm['min_angle_deg']:.1f}°, "
        f"{sm['fault_size']:g} m at the faults -> {sm['background_size']:g} m beyond {sm['fault_influence']:g} m",
        f"  refinement {r['nodes']:,} nodes vs {r['uniform_nodes']:,} for a uniform {sm['fault_size']:g} m mesh "
        f"(saved {100 * r['saved_fraction']:.1f} %)",
    ]


def run_summary(res, total_seconds: float) -> str:
    m = res.mesh
    g = res.grid
    lay = res.layering
    lo, hi = m.bounds()
    from terramesh.input.crs import crs_label  # (late: the CLI starts without PROJ)

    out = [
        "terramesh: mesh summary",
        f"  CRS        {g.crs.name}" + (f" ({label})" if (label := crs_label(g.crs)) != g.crs.name else ""),
        f"  grid       {g.shape[0]} x {g.shape[1]} nodes, spacing {g.spacing[0]:.1f} x {g.spacing[1]:.1f} m, "
        f"z {g.z.min():.1f} .. {g.z.max():.1f} m",
        f"  block      x {lo[0]:.1f} .. {hi[0]:.1f}, y {lo[1]:.1f} .. {hi[1]:.1f}, z {lay.z_bottom:.1f} .. {hi[2]:.1f} m",
        *(_geology_lines(res) if res.geology is not None else [_layers_line(m, lay)]),
        f"  mesh       {m.n_points:,} nodes, {m.n_tets:,} tets, {len(m.boundary_faces):,} boundary faces",
    ]
    out += fault_lines(res)
    uniform = m.lattice.uniform_tets
    if uniform:
        out.append(f"  {m.lattice.kind:<10} {m.n_tets:,} tets = {m.n_tets / uniform:.3f} of the {uniform:,} of the uniform lattice")
    if res.report is not None:
        r = res.report
        q = r.stats.get("quality", {})
        status = "VALID" if r.valid else "INVALID: " + ", ".join(r.failed())
        out.append(f"  validation {status}; min dihedral {q.get('min_dihedral_deg', float('nan')):.2f}°, volume {r.stats['volume']:.6e} m³")
        out += sliver_lines(r)
    times = ", ".join(f"{k} {v:.2f}" for k, v in res.seconds.items())
    out.append(f"  time (s)   {times}; total {total_seconds:.2f}")
    for f in res.files:
        out.append(f"  wrote      {f} ({_fmt_bytes(os.path.getsize(f))})")
    return "\n".join(out)
