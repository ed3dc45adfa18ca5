"""Thumb workspace study (thesis chapter 2.4, table 2.2, figures 2.7-2.8).

For each thumb model of ``hand_models/params/thumb_models.toml`` and each range of
motion of thesis table 2.1 (maximum, grasp), the thumb tip is moved through all
``divisions^5`` joint combinations (13 per DoF in the thesis: 371 293 postures),
and the volume of the alpha shape of the tip cloud is computed. Also measured: the
convex-hull volume, whether the grasp cloud lies inside the maximum-RoM alpha
shape, and the internal rotation of the first metacarpal (third Cardan angle of
eq. 4.36 relative to the trapezium), which a universal-joint thumb cannot produce.

Table 2.1's grasp RoM is not inside its maximum RoM at the MCP (grasp extension 23 deg
against a maximum of 10 deg, grasp adduction 23 deg against 15 deg). A posture beyond
the maximum RoM cannot be reached, so the grasp RoM is clipped to the maximum RoM
("grasp"); the volume of the range as printed ("grasp_table", which is what the
thesis' volumes match) is reported beside it. Whether the grasp cloud lies inside the
maximum-RoM shape is measured: the fraction of its points strictly inside, and how far
the others are from the shape's boundary surface. Those others lie on the workspace's
curved boundary, where the shape's flat facets are chords of it, and thinning moves the
facets in by up to the thinning resolution: a grasp cloud counts as inside when every
point is inside or within ``resolution`` (or, unthinned, within a tenth of ``alpha``) of
the surface.

Writes ``table_2_2.md`` / ``.csv`` (with the thesis' values), ``report.md``,
``alpha_shapes.npz`` (boundary meshes, reopenable), ``fig_2_7_point_cloud.png`` and
``fig_2_8_alpha_shapes.png``.
"""

from __future__ import annotations

import csv
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial import ConvexHull

from hand_models import load_hand
from hand_models.alpha_shape import alpha_shape, thin
from hand_models.generate import ANATOMY_FILE, THUMB_MODELS
from hand_models.workspace import internal_rotation, rom_grid, tip_cloud

THESIS_FILE = Path(__file__).parent / "data" / "thesis_chapter2.toml"
ROM_KEYS = {"thumb_cmc_flexion": "thumb_cmc_fe", "thumb_cmc_abduction": "thumb_cmc_aa",
            "thumb_mcp_flexion": "thumb_mcp_fe", "thumb_mcp_abduction": "thumb_mcp_aa", "thumb_ip": "thumb_ip"}
THESIS_NAMES = {"variant_1": "type_I", "variant_2": "type_II", "variant_3": "type_III", "variant_4": "type_IV",
                "base": "base"}


@dataclass(frozen=True)
class WorkspaceSettings:
    """``divisions`` per DoF; ``alpha`` radius (m; the thesis' 0.5, read as cm);
    ``resolution`` (m) to which clouds are thinned before the tetrahedralisation
    (None: the full cloud; the default alpha / 4 lowers the volumes by about 0.5 %)."""

    divisions: int = 13
    alpha: float = 0.005
    resolution: float | None = 0.00125
    extras: bool = True  # containment check, internal rotation, unclipped grasp volume, meshes


def containment_tolerance(s: WorkspaceSettings) -> float:
    """Distance (m) from the maximum-RoM shape's surface within which a grasp-cloud point
    outside the shape still counts as inside: the thinning resolution (facets move in by
    up to one thinning cube), or alpha / 10 for unthinned clouds (chord sagitta)."""
    return s.resolution if s.resolution else s.alpha / 10


def rom_limits(model, kind: str) -> np.ndarray:
    """Joint limits (rad, one row per DoF in ``theta`` order) of table 2.1's ``kind`` RoM:
    "maximum", "grasp" (clipped to the maximum) or "grasp_table" (as printed)."""
    with open(ANATOMY_FILE, "rb") as f:
        rom = tomllib.load(f)["rom"]
    names = [name for j in model.moving_joints for name in j.urdf_joints]
    missing = [n for n in names if n not in ROM_KEYS]
    if missing:
        raise ValueError(f"{model.name}: no table 2.1 range for joints {missing}")
    if kind not in ("maximum", "grasp", "grasp_table"):
        raise ValueError(f"RoM must be 'maximum', 'grasp' or 'grasp_table', not {kind!r}")
    lim = np.radians([rom["grasp" if kind == "grasp_table" else kind][ROM_KEYS[n]] for n in names])
    if kind == "grasp":
        mx = np.radians([rom["maximum"][ROM_KEYS[n]] for n in names])
        lim = np.column_stack([np.maximum(lim[:, 0], mx[:, 0]), np.minimum(lim[:, 1], mx[:, 1])])
    return lim


def _max_task(name: str, s: WorkspaceSettings) -> dict:
    """Maximum-RoM shape of one model, and the grasp clouds checked against it."""

    t0 = time.perf_counter()
    model = load_hand(f"thumb_{name}")
    theta = rom_grid(rom_limits(model, "maximum"), s.divisions)
    cloud = tip_cloud(model, theta, "thumb_tip")
    shape = alpha_shape(cloud, s.alpha, s.resolution)
    if not s.extras:
        return {"model": name, "rom": "maximum", "points": len(cloud), "volume": shape.volume,
                "seconds": time.perf_counter() - t0}
    out = {"model": name, "rom": "maximum", "points": len(cloud), "volume": shape.volume,
           "hull_volume": ConvexHull(cloud).volume,
           "internal_rotation_max": float(np.max(np.abs(internal_rotation(model, "thumb_metacarpal", theta)))),
           "mesh_points": shape.points, "mesh_faces": shape.boundary_faces()}
    grasp = tip_cloud(model, rom_grid(rom_limits(model, "grasp"), s.divisions), "thumb_tip")
    if s.resolution:
        grasp = grasp[thin(grasp, s.resolution)]
    inside = shape.contains(grasp)
    gap = shape.surface_distance(grasp[~inside]) if np.any(~inside) else np.zeros(1)
    out["grasp_inside_fraction"] = float(inside.mean())
    out["grasp_outside_max_distance"] = float(gap.max())
    out["grasp_inside_tolerance"] = containment_tolerance(s)
    if name == "base":
        out["cloud_sample"] = cloud[np.random.default_rng(0).choice(len(cloud), min(20000, len(cloud)), replace=False)]
    out["seconds"] = time.perf_counter() - t0
    return out


def _grasp_task(name: str, s: WorkspaceSettings) -> dict:
    t0 = time.perf_counter()
    model = load_hand(f"thumb_{name}")
    cloud = tip_cloud(model, rom_grid(rom_limits(model, "grasp"), s.divisions), "thumb_tip")
    shape = alpha_shape(cloud, s.alpha, s.resolution)
    if not s.extras:
        return {"model": name, "rom": "grasp", "points": len(cloud), "volume": shape.volume,
                "seconds": time.perf_counter() - t0}
    table = tip_cloud(model, rom_grid(rom_limits(model, "grasp_table"), s.divisions), "thumb_tip")
    return {"model": name, "rom": "grasp", "points": len(cloud), "volume": shape.volume,
            "table_volume": alpha_shape(table, s.alpha, s.resolution).volume,
            "hull_volume": ConvexHull(cloud).volume,
            "mesh_points": shape.points, "mesh_faces": shape.boundary_faces(),
            "seconds": time.perf_counter() - t0}


def compute(models: tuple[str, ...] = THUMB_MODELS, settings: WorkspaceSettings = WorkspaceSettings(),
            workers: int = 2, progress: Callable[[str], None] = print) -> dict[str, dict]:
    """Run the maximum- and grasp-RoM tasks of every model on ``workers`` processes;
    returns ``{model: {"maximum": {...}, "grasp": {...}}}``."""
    unknown = [m for m in models if m not in THUMB_MODELS]
    if unknown:
        raise ValueError(f"unknown thumb models {unknown}; known: {THUMB_MODELS}")
    results: dict[str, dict] = {m: {} for m in models}
    t0 = time.perf_counter()
    tasks = [(_max_task, m) for m in models] + [(_grasp_task, m) for m in models]  # longest first
    progress(f"{len(tasks)} tasks ({len(models)} models x 2 ranges of motion: tip cloud of "
             f"{settings.divisions}^5 postures, alpha shape) on {workers} processes, the maximum RoM first")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        pending, k = {pool.submit(fn, m, settings) for fn, m in tasks}, 0
        while pending:
            finished, pending = wait(pending, timeout=15.0, return_when=FIRST_COMPLETED)
            elapsed = time.perf_counter() - t0
            if not finished:
                eta = f"ETA {elapsed / k * (len(tasks) - k):.0f} s" if k else "ETA after the first task"
                progress(f"  {k}/{len(tasks)} done, {elapsed:.0f} s elapsed, {eta}")
            for fut in finished:
                k += 1
                r = fut.result()
                results[r["model"]][r["rom"]] = r
                progress(f"[{k}/{len(tasks)}] thumb_{r['model']} {r['rom']} RoM: {r['points']} points, "
                         f"alpha-shape volume {r['volume'] * 1e6:.1f} cm^3 ({r['seconds']:.1f} s; "
                         f"{elapsed:.0f} s elapsed, ETA {elapsed / k * (len(tasks) - k):.0f} s)")
    return results


def write(results: dict[str, dict], settings: WorkspaceSettings, out: Path) -> None:
    """Table 2.2 (Markdown, CSV), the report, the meshes and the two figures."""
    out.mkdir(parents=True, exist_ok=True)
    with open(THESIS_FILE, "rb") as f:
        thesis = tomllib.load(f)
    rows = []
    for m, r in results.items():
        vmax, vgr = r["maximum"]["volume"] * 1e6, r["grasp"]["volume"] * 1e6
        rows.append({"model": m, "volume_max_cm3": vmax, "volume_grasp_cm3": vgr,
                     "reduction_percent": 100 * (1 - vgr / vmax),
                     "volume_grasp_table_cm3": r["grasp"]["table_volume"] * 1e6,
                     "reduction_table_percent": 100 * (1 - r["grasp"]["table_volume"] * 1e6 / vmax),
                     "hull_max_cm3": r["maximum"]["hull_volume"] * 1e6,
                     "hull_grasp_cm3": r["grasp"]["hull_volume"] * 1e6,
                     "grasp_inside_max": r["maximum"]["grasp_inside_fraction"],
                     "grasp_outside_max_mm": r["maximum"]["grasp_outside_max_distance"] * 1e3,
                     "grasp_inside_within_tolerance": bool(r["maximum"]["grasp_outside_max_distance"]
                                                           <= r["maximum"]["grasp_inside_tolerance"]),
                     "mc1_internal_rotation_max_deg": np.degrees(r["maximum"]["internal_rotation_max"])})
    with open(out / "table_2_2.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(float(v)) if not isinstance(v, str) else v) for k, v in row.items()})
    thinning = (f"clouds thinned to one point per {settings.resolution * 1e3:g} mm cube" if settings.resolution
                else "full clouds")
    md = ["# Thumb workspace volumes (cf. thesis table 2.2)", "",
          f"Alpha shapes of the thumb-tip clouds, {settings.divisions} divisions per DoF "
          f"({settings.divisions ** 5} postures per cloud), alpha = {settings.alpha * 1e3:g} mm "
          f"(the thesis' 0.5, read as cm), {thinning}.", "",
          "| model | V max RoM (cm^3) | V grasp RoM (cm^3) | % reduction | grasp RoM as printed: V, % | "
          "thesis (max / grasp / %) | hull max (cm^3) | grasp cloud inside max shape | "
          "MC1 internal rotation max (deg) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        t = THESIS_NAMES.get(row["model"])
        ref = (f"{t}: {thesis['volume_max_cm3'][t]} / {thesis['volume_grasp_cm3'][t]} / "
               f"{thesis['reduction_percent'][t]}" if t else "-")
        md.append(f"| {row['model']} | {row['volume_max_cm3']:.1f} | {row['volume_grasp_cm3']:.1f} | "
                  f"{row['reduction_percent']:.1f} | {row['volume_grasp_table_cm3']:.1f}, "
                  f"{row['reduction_table_percent']:.1f} | {ref} | {row['hull_max_cm3']:.1f} | "
                  f"{'yes' if row['grasp_inside_within_tolerance'] else 'NO'}: "
                  f"{100 * row['grasp_inside_max']:.2f} % strictly, the rest <= {row['grasp_outside_max_mm']:.2f} mm "
                  f"from the surface | "
                  f"{row['mc1_internal_rotation_max_deg']:.3g} |")
    md += ["", "Variants 1-4 stand in for Santos & Valero-Cuevas' types I-IV, whose tables are not "
           "available (see `hand_models/params/thumb_models.toml`); the thesis column pairs them by number only.",
           "", "- The grasp RoM is table 2.1's clipped to the maximum RoM, which it exceeds at the MCP "
           "(extension 23 deg vs 10 deg, adduction 23 deg vs 15 deg); 'as printed' keeps the table's values, "
           "as the thesis did.",
           "- 'grasp cloud inside max shape': yes when every point of the grasp cloud (thinned like the shapes) "
           "lies in the maximum-RoM alpha shape or within "
           f"{containment_tolerance(settings) * 1e3:g} mm of its surface; the fraction strictly inside and the "
           "largest distance of the others from the surface follow. The others lie on the workspace's curved "
           "boundary, of which the shape's flat facets are chords moved in by the thinning.",
           "- MC1 internal rotation: the third Cardan angle (eq. 4.36) of the metacarpal relative to the "
           "trapezium over the maximum RoM; zero to round-off for the universal joint."]
    (out / "table_2_2.md").write_text("\n".join(md) + "\n")
    (out / "report.md").write_text(_report(rows, thesis))
    np.savez_compressed(out / "alpha_shapes.npz", **{
        f"{m}_{rom}_{key}": r[rom][f"mesh_{key}"] for m, r in results.items()
        for rom in ("maximum", "grasp") for key in ("points", "faces")})
    _figures(results, out)


def _report(rows: list[dict], thesis: dict) -> str:
    base = next((r for r in rows if r["model"] == "base"), rows[0])
    ours = [r["volume_max_cm3"] for r in rows if r["model"] in THESIS_NAMES]
    red = [r["reduction_percent"] for r in rows if r["model"] in THESIS_NAMES]
    t_max = list(thesis["volume_max_cm3"].values())
    t_red = list(thesis["reduction_percent"].values())
    return "\n".join([
        "# Thumb workspace: comparison with thesis table 2.2", "",
        f"- Base model: maximum RoM {base['volume_max_cm3']:.0f} cm^3 (thesis {thesis['volume_max_cm3']['base']}), "
        f"grasp RoM {base['volume_grasp_cm3']:.0f} cm^3 (thesis {thesis['volume_grasp_cm3']['base']}), "
        f"reduction {base['reduction_percent']:.1f} % (thesis {thesis['reduction_percent']['base']} %); with the "
        f"grasp RoM as printed (unclipped, as the thesis) {base['volume_grasp_table_cm3']:.0f} cm^3 and "
        f"{base['reduction_table_percent']:.1f} %.",
        f"- Base and variants: maximum-RoM volumes {min(ours):.0f}-{max(ours):.0f} cm^3 (thesis {min(t_max):.0f}-"
        f"{max(t_max):.0f}), reductions {min(red):.1f}-{max(red):.1f} % (thesis {min(t_red):.1f}-{max(t_red):.1f}).",
        "", "Why they differ:",
        "- the segment lengths are Buchholz' ratios for a 188 mm hand (thumb metacarpal 47 mm, proximal 37 mm, "
        "distal 30 mm); the thesis takes its bone dimensions from Santos & Valero-Cuevas' cadaver data, and the "
        "volume scales with the cube of the length;",
        "- the grasp RoM of table 2.1 exceeds its maximum RoM at the MCP; it is clipped here (the thesis' "
        "volumes match the unclipped range, reported beside it);",
        "- the variants are stand-ins for the unavailable Santos & Valero-Cuevas types, built within the "
        "reported spread of the axes (thumb_models.toml), so only the range they span is comparable;",
        "- the thesis' alpha radius 0.5 has no unit in the text; it is read as 0.5 cm here.", ""])


def _figures(results: dict[str, dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    base = results.get("base", next(iter(results.values())))
    sample = base["maximum"].get("cloud_sample")
    if sample is not None:
        fig = plt.figure(figsize=(6, 5))
        ax = fig.add_subplot(projection="3d")
        ax.scatter(*(1e3 * sample.T), s=0.3, c=1e3 * sample[:, 2], cmap="viridis")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_title(f"Thumb-tip cloud, base model, maximum RoM ({len(sample)} of {base['maximum']['points']} points)")
        fig.savefig(out / "fig_2_7_point_cloud.png", dpi=150)
        plt.close(fig)
    n = len(results)
    cols = min(3, n)
    rows = -(-n // cols)
    fig = plt.figure(figsize=(4.2 * cols, 4 * rows))
    for k, (m, r) in enumerate(results.items()):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for rom, colour, alpha in (("maximum", "tab:blue", 0.12), ("grasp", "tab:red", 0.5)):
            pts, faces = 1e3 * r[rom]["mesh_points"], r[rom]["mesh_faces"]
            ax.add_collection3d(Poly3DCollection(pts[faces], facecolor=colour, edgecolor="none", alpha=alpha))
            lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(hi - lo)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_title(f"{m}: {r['maximum']['volume'] * 1e6:.0f} / {r['grasp']['volume'] * 1e6:.0f} cm^3")
    fig.suptitle("Alpha shapes of the thumb-tip workspace: maximum RoM (blue), grasp RoM (red)")
    fig.tight_layout()
    fig.savefig(out / "fig_2_8_alpha_shapes.png", dpi=130)
    plt.close(fig)


def run(out: str | Path, models: tuple[str, ...] = THUMB_MODELS, settings: WorkspaceSettings = WorkspaceSettings(),
        workers: int = 2, progress: Callable[[str], None] = print) -> dict[str, dict]:
    """Compute and write the study into ``out``."""
    results = compute(models, settings, workers, progress)
    write(results, settings, Path(out))
    progress(f"wrote {Path(out) / 'table_2_2.md'} and the figures")
    return results
