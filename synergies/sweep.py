"""Synergy sweeps (thesis tables 6.1-6.3, figures 6.3-6.7).

For one grasp: ``n_z = 15 ... 1`` synergies minimising J1 + J2 and J1 alone, the
independent-joint model as the reference, the hybrid kinematics with ``n_z = 2``
against the pure synergy model with 2, the problem sizes of table 6.3, a coal check
of penetration of every digit into the object at the final posture, and pictures of
the final postures with their contact points. Written as Markdown, CSV, JSON and PNG.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from synergies.closure import GRASPS, ClosureProblem, ClosureResult

# Thesis tables 6.1 (prismatic2) and 6.2 (tripod), every row: n_z -> (J1+J2, J1, J2, only J1);
# None: no solution reported. The thesis' J2 column has negative entries, which eq. 6.5's sum
# of squares cannot give; J1 (m^2) is the comparable column.
THESIS = {
    "prismatic2": {
        15: (-6.06e-14, 2.1e-12, -2.16e-12, 1.46e-13), 14: (-2.87e-12, 1.04e-12, -3.92e-12, 7.01e-14),
        13: (1.31e-11, 2.41e-12, -1.55e-11, 7.83e-14), 12: (-1.56e-12, 2.23e-12, -3.79e-12, 2.17e-13),
        11: (2e-12, 2e-12, -2.11e-15, 1.7e-13), 10: (5.82e-10, 2.92e-12, 5.79e-10, 2.21e-13),
        9: (-1.67e-13, 2.79e-12, -2.96e-12, 3.01e-13), 8: (9.89e-12, 9.96e-12, -7.04e-14, 1.24e-13),
        7: (-4.21e-12, 2.91e-12, -7.12e-12, 1.29e-13), 6: (4.63e-12, 5.8e-12, -1.17e-12, 1.02e-13),
        5: (3.32e-12, 6.09e-12, -2.77e-12, 4.85e-13), 4: (8.64e-09, 8.65e-09, -1.57e-11, 2.4e-12),
        3: (1.06e-05, 1.06e-05, 2.72e-10, 1.29e-13), 2: (None, None, None, 8.93e-14),
        1: (None, None, None, 1.18e-13),
    },
    "tripod": {
        15: (1.42e-11, 2.71e-12, 1.14e-11, 4.13e-13), 14: (1.41e-11, 2.52e-12, 1.15e-11, 2.06e-12),
        13: (3.38e-12, 2.59e-13, 3.12e-12, 1.32e-14), 12: (4.6e-12, 4.41e-13, 4.16e-12, 3.75e-13),
        11: (4.32e-12, 3.08e-13, 4.01e-12, 4.76e-12), 10: (5.68e-12, 3.93e-13, 5.21e-12, 7.7e-17),
        9: (6.39e-11, 7.51e-12, 5.6e-11, 3.38e-13), 8: (1.51e-11, 7.69e-13, 1.44e-11, 1.38e-12),
        7: (7.07e-12, 7.6e-13, 6.31e-12, 9.56e-12), 6: (5.65e-11, 3.01e-12, 5.35e-11, 3.75e-11),
        5: (1.55e-11, 3.38e-13, 1.52e-11, 4.56e-13), 4: (5.38e-11, 9.57e-12, 4.43e-11, 7.12e-13),
        3: (4.54e-08, 4.51e-08, 2.88e-10, 2.78e-22), 2: (5.13e-06, 4.25e-06, 8.86e-07, 2.51e-10),
        1: (1.59e-05, 1.35e-05, 2.44e-06, 6.99e-13),
    },
}


START_TEXT = {"mean": "Santello's mean posture", "reference": "the open reference posture"}


def penetration(problem: ClosureProblem, result: ClosureResult) -> dict[str, float]:
    """Signed distance (m, negative = penetration) from each digit cylinder of the hand to
    the object at the final posture, with coal."""
    import coal

    g = problem.grasp
    if g.shape == "sphere":
        shape, rotation = coal.Sphere(result.radius), np.eye(3)
    else:
        shape = coal.Cylinder(result.radius, 2 * g.half_length)
        a = np.asarray(g.axis, float) / np.linalg.norm(g.axis)
        x = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 0, 1.0])
        x /= np.linalg.norm(x)
        rotation = np.column_stack([x, np.cross(a, x), a])
    return problem.model.signed_distances(result.thetas[-1], shape, rotation, g.centre, kind=coal.Cylinder)


# the sweep's solutions whose closing motions ``dmocc synergies`` animates: label -> file stem
ANIMATED = {"synergy n_z=15 J1+J2": "synergy_15", "hybrid n_z=2 J2": "hybrid_2"}


def run_sweep(grasp: str, out: str | Path, nodes: int = 10, n_z_values=range(15, 0, -1),
              progress: Callable[[str], None] = print, reference: bool = True,
              hybrid: bool = True, start: str = "mean", radius: float | None = None) -> dict:
    """The whole chapter 6 experiment for one grasp, from the ``start`` posture ("mean":
    Santello's mean posture, "reference": the open hand), for an object of nominal ``radius``
    (m; default the grasp's own); returns the rows written, the problem sizes, the results by
    label and the hand ``model`` (``dmocc synergies`` exports the closing motions of
    ``ANIMATED`` as HTML animations from them)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = GRASPS[grasp] if radius is None else GRASPS[grasp].resized(radius)
    problem = ClosureProblem(spec, nodes, start=start)
    t0 = time.perf_counter()
    rows, results = [], {}
    n_z_values = list(n_z_values)
    total = 2 * (int(reference) + len(n_z_values))
    total += (int(2 not in n_z_values) + 1) if hybrid else 0

    def record(r: ClosureResult, label: str) -> None:
        pen = min(penetration(problem, r).values())
        rows.append({"kinematics": r.kinematics, "n_z": r.n_z, "objective": r.objective, "closed": r.closed,
                     "success": r.success,
                     "status": r.status, "J1": r.J1, "J2": r.J2, "J1+J2": r.J1 + r.J2, "radius": r.radius,
                     "iterations": r.iterations, "solve_time": r.solve_time, "max_violation": r.max_violation,
                     "min_digit_distance": pen})
        results[label] = r
        elapsed = time.perf_counter() - t0
        progress(f"[{len(rows)}/{total}] {grasp} {label}: {'closed' if r.closed else 'not closed'} ({r.status}), "
                 f"J1 {r.J1:.2e}, J2 {r.J2:.2e}, closest digit {pen * 1e3:+.2f} mm ({r.solve_time:.1f} s; "
                 f"{elapsed:.0f} s so far, ETA {elapsed * (total - len(rows)) / len(rows):.0f} s)")

    for objective in ("J1+J2", "J1"):
        if reference:
            record(problem.solve("independent", 15, objective), f"independent {objective}")
        for n_z in n_z_values:
            record(problem.solve("synergy", n_z, objective), f"synergy n_z={n_z} {objective}")
    if hybrid:
        if "synergy n_z=2 J1+J2" not in results:
            record(problem.solve("synergy", 2, "J1+J2"), "synergy n_z=2 J1+J2")
        warm = results["synergy n_z=2 J1+J2"]  # the hybrid problem starts from the 2-synergy motion
        record(problem.solve("hybrid", 2, "J2", initial_guess=warm, options={"max_iter": 1000}), "hybrid n_z=2 J2")
    sizes = {k: problem.problem_size(k, 2) for k in ("independent", "synergy", "hybrid")}
    _write(grasp, problem, rows, results, sizes, out)
    return {"rows": rows, "sizes": sizes, "results": results, "model": problem.model}


def _write(grasp, problem, rows, results, sizes, out: Path) -> None:
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
    (out / "sweep.json").write_text(json.dumps({"grasp": grasp, "nodes": problem.N, "start": problem.start,
                                                "rows": rows, "sizes": sizes},
                                               indent=1))
    by = {(r["kinematics"], r["n_z"], r["objective"]): r for r in rows}
    table = "6.1" if grasp == "prismatic2" else "6.2"
    md = [f"# Synergy sweep: {problem.grasp.description} (cf. thesis table {table})", "",
          f"Full hand (free wrist + 21 finger DoF), {problem.N} nodes, starting from "
          f"{START_TEXT[problem.start]}, contacts on "
          f"{', '.join(problem.grasp.contacts)}; object radius free within +-20 %. J1 in m^2 (eq. 6.4), J2 "
          "dimensionless (eq. 6.5); 'not closed': J1 >= 1e-10 m^2 or a constraint violated by more than 1e-6 (cm). "
          "'closest digit': smallest coal distance of any digit cylinder to the object at the final posture "
          "(negative = penetration). IPOPT is capped at 300 iterations: the optimum J = 0 is degenerate.", "",
          "| n_z | J1+J2 | J1 | J2 | closest digit (mm) | only J1 | thesis J1 (of J1+J2) / only J1 |", "|---|---|---|---|---|---|---|"]
    for n_z in sorted({r["n_z"] for r in rows if r["kinematics"] == "synergy"}, reverse=True):
        a, b = by.get(("synergy", n_z, "J1+J2")), by.get(("synergy", n_z, "J1"))
        ref = THESIS.get(grasp, {}).get(n_z)
        ref_text = "-" if ref is None else " / ".join("-" if v is None else f"{v:.2e}" for v in (ref[1], ref[3]))
        flag = "" if a["closed"] else " (not closed)"
        md.append(f"| {n_z} | {a['J1+J2']:.2e}{flag} | {a['J1']:.2e} | {a['J2']:.2e} | "
                  f"{a['min_digit_distance'] * 1e3:+.2f} | {b['J1']:.2e}{'' if b['closed'] else ' (not closed)'} | "
                  f"{ref_text} |")
    ours, only = ([r["n_z"] for r in sorted(rows, key=lambda r: r["n_z"])
                   if r["kinematics"] == "synergy" and r["objective"] == o and r["closed"]] for o in ("J1+J2", "J1"))
    theirs = sorted(n for n, v in THESIS.get(grasp, {}).items() if v[1] is not None and v[1] < 1e-10)
    md += ["", f"J1 + J2 closes (J1 < 1e-10 m^2) with n_z in {ours} (thesis: {theirs}); J1 alone with {only}."]
    ind = by.get(("independent", 15, "J1+J2"))
    hyb = by.get(("hybrid", 2, "J2"))
    syn2 = by.get(("synergy", 2, "J1+J2"))
    if ind:
        md += ["", f"Independent joints (reference): J1 {ind['J1']:.2e}, J2 {ind['J2']:.2e}, closest digit "
               f"{ind['min_digit_distance'] * 1e3:+.2f} mm."]
    if hyb and syn2:
        md += ["", "## Hybrid kinematics (eq. 6.9), n_z = 2", "",
               "| kinematics | J1 | J2 | closed | closest digit (mm) |", "|---|---|---|---|---|",
               f"| synergy, n_z = 2, J1+J2 | {syn2['J1']:.2e} | {syn2['J2']:.2e} | {syn2['closed']} | "
               f"{syn2['min_digit_distance'] * 1e3:+.2f} |",
               f"| hybrid, n_z = 2, J2 with gaps as constraints | {hyb['J1']:.2e} | {hyb['J2']:.2e} | "
               f"{hyb['closed']} | {hyb['min_digit_distance'] * 1e3:+.2f} |"]
    md += ["", "## Problem size (cf. table 6.3, X_red: posture unknowns)", "",
           "| kinematics | size (X_red) | here, N = %d, n_z = 2 |" % problem.N, "|---|---|---|",
           f"| constraint based (independent) | (6 + 21) N | {sizes['independent']} |",
           f"| synergy based | (6 + n_z) N | {sizes['synergy']} |",
           f"| hybrid | (6 + n_z)(N - 2) + (6 + 21) 2 | {sizes['hybrid']} |", "",
           "The thesis' hand has 20 finger DoF (S drives all of them); this full hand has 21 (the thumb MCP "
           "abduction of its nino MCP is not driven by S and stays fixed in the synergy model). The sizes are "
           "the thesis' count of eq. 6.9's unknowns; the program solved here has "
           f"{problem.program.num_vars} variables for every kinematics (the bounds select which move): the "
           "increments z_n and v_n, the finger angles of every node and the wrist pose at nodes N - 2 and N "
           "(lifted, see synergies/closure.py), the contact points and the radius."]
    (out / "sweep.md").write_text("\n".join(md) + "\n")
    _pictures(problem, results, out)


def _pictures(problem, results: dict, out: Path) -> None:
    """Final postures with contact points (figures 6.3-6.7), headless with matplotlib."""
    import coal
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pinocchio as pin

    picks = [k for k in ("independent J1+J2", "synergy n_z=15 J1+J2", "synergy n_z=15 J1", "synergy n_z=5 J1+J2",
                         "synergy n_z=2 J1+J2", "hybrid n_z=2 J2") if k in results]
    fig = plt.figure(figsize=(4.2 * 3, 4 * ((len(picks) + 2) // 3)))
    model = problem.model
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 14), np.linspace(-1, 1, 2))
    for k, label in enumerate(picks):
        r = results[label]
        ax = fig.add_subplot((len(picks) + 2) // 3, 3, k + 1, projection="3d")
        data, gdata = model.pin_model.createData(), model.pin_geometry.createData()
        pin.forwardKinematics(model.pin_model, data, r.thetas[-1])
        pin.updateGeometryPlacements(model.pin_model, data, model.pin_geometry, gdata)
        for go, M in zip(model.pin_geometry.geometryObjects, gdata.oMg):
            if isinstance(go.geometry, coal.Cylinder):
                rr, h = go.geometry.radius, go.geometry.halfLength
                local = np.stack([rr * np.cos(u), rr * np.sin(u), h * v])
                world = np.einsum("ij,jkl->ikl", M.rotation, local) + M.translation[:, None, None]
                ax.plot_surface(*(1e3 * world), color=(0.93, 0.78, 0.67), alpha=0.7, linewidth=0)
        g = problem.grasp
        c = np.asarray(g.centre)
        if g.shape == "sphere":
            uu, ww = np.meshgrid(np.linspace(0, 2 * np.pi, 20), np.linspace(0, np.pi, 10))
            obj = c[:, None, None] + r.radius * np.stack([np.sin(ww) * np.cos(uu), np.sin(ww) * np.sin(uu), np.cos(ww)])
        else:
            a = np.asarray(g.axis) / np.linalg.norm(g.axis)
            x = np.cross(a, [1.0, 0, 0])
            x /= np.linalg.norm(x)
            y = np.cross(a, x)
            uu, vv = np.meshgrid(np.linspace(0, 2 * np.pi, 20), np.linspace(-g.half_length, g.half_length, 2))
            obj = (c[:, None, None] + r.radius * (np.cos(uu) * x[:, None, None] + np.sin(uu) * y[:, None, None])
                   + vv * a[:, None, None])
        ax.plot_surface(*(1e3 * obj), color="tab:blue", alpha=0.3, linewidth=0)
        ax.scatter(*(1e3 * r.contact_points.T), color="k", s=25, depthshade=False, label="contact points")
        for setter, ci in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), 1e3 * c):
            setter(ci - 80, ci + 80)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_title(f"{label}\nJ1 {r.J1:.1e} m^2, J2 {r.J2:.1e}", fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{problem.grasp.description}: final postures")
    fig.tight_layout()
    fig.savefig(out / "postures.png", dpi=110)
    plt.close(fig)
