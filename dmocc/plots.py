"""Figures of grasp solutions (thesis chapter 5), written as PNG and SVG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLORS = {"J0": "0.4", "J1": "tab:blue", "J2": "tab:orange", "J3": "tab:green", "J4": "tab:red"}
NAMES = {"J0": "J0 feasible", "J1": "J1 contact centroid", "J2": "J2 torque rate", "J3": "J3 normal forces",
         "J4": "J4 comfort", "weighted": "weighted"}


def _label(obj: str) -> str:
    return f"X{obj[1]}: {NAMES.get(obj, obj)}" if obj.startswith("J") else obj


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> list[Path]:
    fig.tight_layout()
    out = [path.with_suffix(".png"), path.with_suffix(".svg")]
    for p in out:
        fig.savefig(p, dpi=120)
    return out


def study_figures(solutions: dict, problem, out: Path) -> list[Path]:
    """Torques (fig. 5.4), contact forces (fig. 5.5) and contact point locations (fig. 5.3)."""
    plt = _plt()
    written = []
    names = problem.joint_names
    picks = [n for n in names if n.startswith("thumb_cmc")][:2] + \
            [n for n in names if "_mcp" in n and not n.startswith("thumb")][:2]
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=False)
    for ax, joint in zip(axes.flat, picks):
        j = names.index(joint)
        for obj, sol in solutions.items():
            t = sol.derived["t"]
            tau = sol.variables["tau"][:, j]
            ax.plot(t, tau, color=COLORS[obj], label=_label(obj))  # node torques, linear in between
        ax.set_title(joint)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("torque (N m)")
    axes.flat[0].legend(title="solution")
    written += _save(fig, out / "torques")
    plt.close(fig)

    fig, axes = plt.subplots(1, problem.nc, figsize=(4.5 * problem.nc, 3.8), squeeze=False)
    for c, ax in enumerate(axes.flat):
        for obj, sol in solutions.items():
            t = sol.derived["t_contact"]
            f = np.linalg.norm(sol.derived["contact_force"][:, c], axis=1)
            ax.plot(t, f, color=COLORS[obj], marker=".", label=_label(obj))
        ax.set_title(f"contact {c}: {problem.scenario.contacts[c].body}")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("contact force |f| (N)")
        ax.set_yscale("symlog", linthresh=1e-3)
    axes.flat[0].legend(title="solution")
    written += _save(fig, out / "contact_forces")
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for obj, sol in solutions.items():
        rho, rho_o = sol.variables["rho"], sol.variables["rho_obj"]
        for c in range(problem.nc):
            ang = np.degrees(np.arctan2(rho[c, 1], rho[c, 0]))
            axes[0].scatter(rho[c, 2] * 1e3, ang, color=COLORS[obj], marker="os^v"[c % 4],
                            label=_label(obj) if c == 0 else None)
            axes[1].scatter(*_object_coordinates(problem, c, rho_o[c]), color=COLORS[obj], marker="os^v"[c % 4])
    axes[0].set_xlabel("position along the digit axis rho_3 (mm)")
    axes[0].set_ylabel("angle around the digit (deg)")
    axes[0].set_title("contact points on the digits (marker = contact)")
    axes[1].set_xlabel(_object_axis_labels(problem)[0])
    axes[1].set_ylabel(_object_axis_labels(problem)[1])
    axes[1].set_title("contact points on the object")
    axes[0].legend(title="solution")
    written += _save(fig, out / "contact_points")
    plt.close(fig)
    quality = {obj: sol.info.get("quality") for obj, sol in solutions.items() if sol.info.get("quality")}
    if quality:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
        for ax, key, title in ((axes[0], "Q1", "grasp isotropy Q1 (eq. 3.29)"),
                               (axes[1], "Q2", "uniformity of transformation Q2 (eq. 3.30)")):
            objs = list(quality)
            ax.bar(range(len(objs)), [quality[o][key] for o in objs], color=[COLORS.get(o, "0.5") for o in objs])
            ax.set_xticks(range(len(objs)), [f"X{o[1]}" for o in objs])
            ax.set_ylabel(f"{key} (dimensionless)")
            ax.set_title(title)
        handles = [plt.Rectangle((0, 0), 1, 1, color=COLORS.get(o, "0.5")) for o in quality]
        axes[1].legend(handles, [_label(o) for o in quality], fontsize=7)
        written += _save(fig, out / "quality")
        plt.close(fig)
    return written


class _Saved:
    """What the figures need of a problem, rebuilt from a saved solution's metadata."""

    def __init__(self, sol):
        from types import SimpleNamespace

        from dmocc.scenario import load, object_from_spec

        info = sol.info
        scenario = None
        if not info.get("object") or not info.get("faces"):
            scenario = load(sol.scenario)
        self.joint_names = info["joint_names"]
        self.nc = info["n_c"]
        self.scenario = SimpleNamespace(contacts=[SimpleNamespace(body=b) for b in info["contacts"]])
        self.obj = object_from_spec(info.get("object") or scenario.object)
        faces = info.get("faces")
        if not faces:
            from hand_models.objects import default_face

            faces = [c.face or default_face(self.obj) for c in scenario.contacts]
        self.faces = faces


def plot_directory(directory: str | Path) -> list[Path]:
    """Write the figures of a solution directory, or of a study directory (its J0..J4
    solutions side by side), into that directory."""
    from dmocc.solution import GraspSolution

    path = Path(directory)
    if (path / "metadata.json").is_file():
        solutions = {None: GraspSolution.load(path)}
        solutions = {solutions[None].objective: solutions[None]}
    else:
        solutions = {p.name: GraspSolution.load(p) for p in sorted(path.iterdir())
                     if p.is_dir() and (p / "metadata.json").is_file()}
    if not solutions:
        raise ValueError(f"{path} holds no saved solution (metadata.json) nor a study of them")
    written = study_figures(solutions, _Saved(next(iter(solutions.values()))), path)
    for name, sol in solutions.items():
        target = path if len(solutions) == 1 else path / name
        written += snapshot_figure(sol, target)
    return written


def _object_coordinates(problem, c: int, rho) -> tuple[float, float]:
    """Plot coordinates of an object contact point: (axial mm, angle deg) on a cylinder or
    sphere, the two in-face coordinates (mm) on a box face."""
    from hand_models.objects import BOX_FACES, Box

    if isinstance(problem.obj, Box):
        k, _ = BOX_FACES[problem.faces[c]]
        a, b = [i for i in range(3) if i != k]
        return rho[a] * 1e3, rho[b] * 1e3
    return rho[2] * 1e3, float(np.degrees(np.arctan2(rho[1], rho[0])))


def _object_axis_labels(problem) -> tuple[str, str]:
    from hand_models.objects import Box

    if isinstance(problem.obj, Box):
        return "first in-face coordinate (mm)", "second in-face coordinate (mm)"
    return "object coordinate rho_3 (mm)", "angle atan2(rho_2, rho_1) (deg)"


def snapshot_figure(solution, out: Path, nodes: tuple[int, ...] | None = None) -> list[Path]:
    """Hand and object at two (or more) time nodes superimposed, as thesis figures 5.2/5.6/
    5.10/5.14 (default: the start, the closure node and the last node), drawn headless
    with matplotlib from the collision geometry (cylinders, boxes) of the hand."""
    import coal
    import pinocchio as pin

    from dmocc.scenario import load, object_from_spec
    from hand_models import load_hand

    plt = _plt()
    sol = solution
    info = sol.info
    model = load_hand(info.get("hand") or load(sol.scenario).hand)
    obj = object_from_spec(info.get("object") or load(sol.scenario).object)
    nk, n = info["N_k"], len(sol.derived["t"])
    nodes = nodes or (0, nk, n - 1)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    data, gdata = model.pin_model.createData(), model.pin_geometry.createData()
    shades = plt.cm.viridis(np.linspace(0.1, 0.85, len(nodes)))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(-1, 1, 2))
    for node, colour in zip(nodes, shades):
        pin.forwardKinematics(model.pin_model, data, sol.variables["theta"][node])
        pin.updateGeometryPlacements(model.pin_model, data, model.pin_geometry, gdata)
        for go, M in zip(model.pin_geometry.geometryObjects, gdata.oMg):
            shape = go.geometry
            if isinstance(shape, coal.Cylinder):
                r, h = shape.radius, shape.halfLength
                local = np.stack([r * np.cos(u), r * np.sin(u), h * v])
            elif isinstance(shape, coal.Box):
                a = shape.halfSide
                local = np.stack([*np.meshgrid([-a[0], a[0]], [-a[1], a[1]], indexing="ij"), np.full((2, 2), a[2])])
                world = np.einsum("ij,jkl->ikl", M.rotation, local) + M.translation[:, None, None]
                ax.plot_surface(*(1e3 * world), color=colour, alpha=0.5, linewidth=0)
                local = local * np.array([1, 1, -1])[:, None, None]
            else:
                continue
            world = np.einsum("ij,jkl->ikl", M.rotation, local) + M.translation[:, None, None]
            ax.plot_surface(*(1e3 * world), color=colour, alpha=0.55, linewidth=0)
        ax.plot([], [], color=colour, label=f"node {node}, t = {sol.derived['t'][node]:.3f} s")
        phi, D = sol.derived["q_obj"][node, :3], sol.derived["q_obj"][node, 3:].reshape(3, 3).T
        if hasattr(obj, "half_length"):
            local = np.stack([obj.radius * np.cos(u), obj.radius * np.sin(u), obj.half_length * v])
        elif hasattr(obj, "half_extents"):
            a = obj.half_extents
            local = np.stack([*np.meshgrid([-a[0], a[0]], [-a[1], a[1]], indexing="ij"), np.full((2, 2), a[2])])
        else:
            w = np.linspace(0, np.pi, 9)
            uu, ww = np.meshgrid(np.linspace(0, 2 * np.pi, 16), w)
            local = obj.radius * np.stack([np.sin(ww) * np.cos(uu), np.sin(ww) * np.sin(uu), np.cos(ww)])
        world = np.einsum("ij,jkl->ikl", D, local) + phi[:, None, None]
        ax.plot_surface(*(1e3 * world), color="tab:blue", alpha=0.35, linewidth=0)
    centre = 1e3 * sol.derived["q_obj"][nk, :3]
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - 90, c + 90)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"{sol.scenario} {_label(sol.objective)}: postures at {len(nodes)} nodes")
    ax.legend(fontsize=8, loc="upper left")
    written = _save(fig, Path(out) / "snapshot")
    plt.close(fig)
    return written
