"""Figures of grasp solutions (thesis chapter 5), written as PNG and SVG."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmocc.scenario import load, object_from_spec
from dmocc.solution import GraspSolution
from hand_models import load_hand
from hand_models.objects import BOX_FACES, Box, default_face
from hand_models.rotations import director_rotation

COLORS = {"J0": "0.4", "J1": "tab:blue", "J2": "tab:orange", "J3": "tab:green", "J4": "tab:red"}
# X0 (the feasible start of the others) wide and pale underneath, the optima dashed on top, so
# that solutions lying on one another stay visible
STYLES = {"J0": dict(linewidth=4.0, alpha=0.45, linestyle="-"), "J1": dict(linewidth=1.4, linestyle="-"),
          "J2": dict(linewidth=1.4, linestyle="--"), "J3": dict(linewidth=1.4, linestyle="-."),
          "J4": dict(linewidth=1.4, linestyle=":")}
MARKERS = "os^vDP"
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


def _equal_pairs(solutions: dict) -> list[str]:
    """``"X0 = X1"`` for each pair of solutions whose torque trajectories are the same (their
    curves lie on one another; the figure says so)."""
    objs, out = list(solutions), []
    for i, a in enumerate(objs):
        for b in objs[i + 1:]:
            ta, tb = (np.asarray(solutions[o].variables["tau"]) for o in (a, b))
            if ta.shape == tb.shape and np.allclose(ta, tb, rtol=0.0, atol=1e-9):
                out.append(f"{_label(a).split(':')[0]} = {_label(b).split(':')[0]}")
    return out


def _legend_below(fig, axes, ncol: int = 3, **kwargs) -> None:
    """One legend for the figure, below its axes (it covers no data)."""
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False, **kwargs)


def _save_with_legend(fig, path: Path, rows: int) -> list[Path]:
    fig.tight_layout(rect=(0, 0.06 * rows, 1, 1))
    out = [path.with_suffix(".png"), path.with_suffix(".svg")]
    for p in out:
        fig.savefig(p, dpi=120)
    return out


def study_figures(solutions: dict, out: Path, joints: list[str] | None = None) -> list[Path]:
    """Torques of ``joints`` (default: every joint; fig. 5.4), contact forces (fig. 5.5) and
    contact point locations (fig. 5.3) of the solutions of one scenario (by objective); Q1 and
    Q2 at the closure node."""
    plt = _plt()
    written = []
    layout = _Layout.of(next(iter(solutions.values())))
    names = layout.joint_names
    joints = list(names) if joints is None else list(joints)
    unknown = [j for j in joints if j not in names]
    if unknown:
        raise ValueError(f"no joint {', '.join(map(repr, unknown))} in the hand; its joints: {', '.join(names)}")
    cols = min(4, len(joints))
    rows = int(np.ceil(len(joints) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.5 * rows + 0.6), squeeze=False)
    for ax, joint in zip(axes.flat, joints):
        j = names.index(joint)
        for obj, sol in solutions.items():
            ax.plot(sol.derived["t"], sol.variables["tau"][:, j], color=COLORS.get(obj, "0.5"),
                    label=_label(obj), **STYLES.get(obj, {}))  # node torques, linear in between
        ax.set_title(joint, fontsize=9)
        ax.set_xlabel("time t (s)", fontsize=8)
        ax.set_ylabel("torque (N m)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(joints):]:
        ax.set_visible(False)
    _legend_below(fig, axes, ncol=len(solutions), title="solution (X0 wide and pale underneath)")
    same = _equal_pairs(solutions)
    if same:
        fig.suptitle("equal solutions (every torque within 1e-9 N m): " + ", ".join(same), fontsize=9)
    written += _save_with_legend(fig, out / "torques", 1 if rows > 2 else 2)
    plt.close(fig)

    fig, axes = plt.subplots(1, layout.nc, figsize=(4.5 * layout.nc, 4.3), squeeze=False)
    for c, ax in enumerate(axes.flat):
        for obj, sol in solutions.items():
            t = sol.derived["t_contact"]
            f = np.linalg.norm(sol.derived["contact_force"][:, c], axis=1)
            ax.plot(t, f, color=COLORS.get(obj, "0.5"), marker=".", label=_label(obj), **STYLES.get(obj, {}))
        ax.set_title(f"contact {c}: {layout.bodies[c]}")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("contact force |f| (N)")
        ax.set_yscale("symlog", linthresh=1e-3)
    _legend_below(fig, axes, ncol=len(solutions))
    written += _save_with_legend(fig, out / "contact_forces", 2)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(9, 4.4), squeeze=False)
    axes = axes.ravel()
    for obj, sol in solutions.items():
        rho, rho_o = sol.variables["rho"], sol.variables["rho_obj"]
        for c in range(layout.nc):
            ang = np.degrees(np.arctan2(rho[c, 1], rho[c, 0]))
            axes[0].scatter(rho[c, 2] * 1e3, ang, color=COLORS.get(obj, "0.5"), marker=MARKERS[c % len(MARKERS)])
            axes[1].scatter(*_object_coordinates(layout, c, rho_o[c]), color=COLORS.get(obj, "0.5"),
                            marker=MARKERS[c % len(MARKERS)])
    axes[0].set_xlabel("position along the digit axis rho_3 (mm)")
    axes[0].set_ylabel("angle around the digit (deg)")
    axes[0].set_title("contact points on the digits")
    axes[1].set_xlabel(_object_axis_labels(layout)[0])
    axes[1].set_ylabel(_object_axis_labels(layout)[1])
    axes[1].set_title("contact points on the object")
    from matplotlib.lines import Line2D

    keys = [Line2D([], [], color=COLORS.get(o, "0.5"), marker="o", linestyle="", label=_label(o)) for o in solutions]
    keys += [Line2D([], [], color="k", marker=MARKERS[c % len(MARKERS)], linestyle="", fillstyle="none",
                    label=f"contact {c}: {layout.bodies[c]}") for c in range(layout.nc)]
    fig.legend(handles=keys, loc="lower center", ncol=4, fontsize=8, frameon=False,
               title="colour: solution; marker: contact")
    written += _save_with_legend(fig, out / "contact_points", 3)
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
        fig.legend(handles, [_label(o) for o in quality], loc="lower center", ncol=3, fontsize=8, frameon=False)
        written += _save_with_legend(fig, out / "quality", 2)
        plt.close(fig)
    return written


@dataclass(frozen=True)
class _Layout:
    """What the figures need of a scenario (joints, contact bodies, object, faces), read from a
    solution's metadata (files written before ``object`` and ``faces`` were saved: from its
    scenario)."""

    joint_names: list[str]
    bodies: list[str]
    obj: object
    faces: list[str]

    @property
    def nc(self) -> int:
        return len(self.bodies)

    @classmethod
    def of(cls, sol) -> "_Layout":
        info = sol.info
        scenario = load(sol.scenario) if not info.get("object") or not info.get("faces") else None
        obj = object_from_spec(info.get("object") or scenario.object)
        faces = info.get("faces") or [c.face or default_face(obj) for c in scenario.contacts]
        return cls(list(info["joint_names"]), list(info["contacts"]), obj, list(faces))


def plot_directory(directory: str | Path, joints: list[str] | None = None) -> list[Path]:
    """Write the figures of a solution directory, or of a study directory (its J0..J4
    solutions side by side), into that directory (torques of ``joints``, default all)."""

    path = Path(directory)
    if (path / "metadata.json").is_file():
        solutions = {None: GraspSolution.load(path)}
        solutions = {solutions[None].objective: solutions[None]}
    else:
        solutions = {p.name: GraspSolution.load(p) for p in sorted(path.iterdir())
                     if p.is_dir() and (p / "metadata.json").is_file()}
    if not solutions:
        raise ValueError(f"{path} holds no saved solution (metadata.json) nor a study of them")
    written = study_figures(solutions, path, joints)
    for name, sol in solutions.items():
        target = path if len(solutions) == 1 else path / name
        written += snapshot_figure(sol, target)
    return written


def _object_coordinates(layout, c: int, rho) -> tuple[float, float]:
    """Plot coordinates of an object contact point: (axial mm, angle deg) on a cylinder or
    sphere, the two in-face coordinates (mm) on a box face."""

    if isinstance(layout.obj, Box):
        k, _ = BOX_FACES[layout.faces[c]]
        a, b = [i for i in range(3) if i != k]
        return rho[a] * 1e3, rho[b] * 1e3
    return rho[2] * 1e3, float(np.degrees(np.arctan2(rho[1], rho[0])))


def _object_axis_labels(layout) -> tuple[str, str]:
    if isinstance(layout.obj, Box):
        return "first in-face coordinate (mm)", "second in-face coordinate (mm)"
    return "object coordinate rho_3 (mm)", "angle atan2(rho_2, rho_1) (deg)"


def snapshot_figure(solution, out: Path, nodes: tuple[int, ...] | None = None) -> list[Path]:
    """Hand and object at two (or more) time nodes superimposed, as thesis figures 5.2/5.6/
    5.10/5.14 (default: the start, the closure node and the last node), drawn headless
    with matplotlib from the collision geometry (cylinders, boxes) of the hand."""
    import coal
    import pinocchio as pin


    plt = _plt()
    sol = solution
    info = sol.info
    model = load_hand(info.get("hand") or load(sol.scenario).hand, mounted=True)
    obj = object_from_spec(info.get("object") or load(sol.scenario).object)
    nk, n = info["N_k"], len(sol.derived["t"])
    nodes = nodes or (0, nk, n - 1)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    data, gdata = model.pin_model.createData(), model.pin_geometry.createData()
    shades = plt.cm.viridis(np.linspace(0.1, 0.85, len(nodes)))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(-1, 1, 2))
    points = []  # everything drawn (mm), for the limits
    for node, colour in zip(nodes, shades):
        pin.forwardKinematics(model.pin_model, data, sol.variables["theta"][node])
        pin.updateGeometryPlacements(model.pin_model, data, model.pin_geometry, gdata)
        for go, M in zip(model.pin_geometry.geometryObjects, gdata.oMg):
            shape = go.geometry
            if isinstance(shape, coal.Cylinder):
                r, h = shape.radius, shape.halfLength
                local = np.stack([r * np.cos(u), r * np.sin(u), h * v])
            elif isinstance(shape, coal.Box):  # its six faces
                a = np.asarray(shape.halfSide, float)
                for k in range(3):
                    i, j = [m for m in range(3) if m != k]
                    for sign in (-1.0, 1.0):
                        local = np.empty((3, 2, 2))
                        local[i], local[j] = np.meshgrid([-a[i], a[i]], [-a[j], a[j]], indexing="ij")
                        local[k] = sign * a[k]
                        world = np.einsum("ij,jkl->ikl", M.rotation, local) + M.translation[:, None, None]
                        ax.plot_surface(*(1e3 * world), color=colour, alpha=0.3, linewidth=0)
                        points.append(1e3 * world.reshape(3, -1))
                continue
            else:
                continue
            world = np.einsum("ij,jkl->ikl", M.rotation, local) + M.translation[:, None, None]
            ax.plot_surface(*(1e3 * world), color=colour, alpha=0.55, linewidth=0)
            points.append(1e3 * world.reshape(3, -1))
        ax.plot([], [], color=colour, label=f"node {node}, t = {sol.derived['t'][node]:.3f} s")
        phi, D = sol.derived["q_obj"][node, :3], director_rotation(sol.derived["q_obj"][node])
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
        points.append(1e3 * world.reshape(3, -1))
    drawn = np.concatenate(points, axis=1)
    lo, hi = drawn.min(axis=1), drawn.max(axis=1)  # every body and the object, in one cube
    centre, half = (lo + hi) / 2, 0.55 * float(np.max(hi - lo))
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"{sol.scenario} {_label(sol.objective)}: postures at {len(nodes)} nodes")
    ax.legend(fontsize=8, loc="upper left")
    written = _save(fig, Path(out) / "snapshot")
    plt.close(fig)
    return written
