"""Figures of grasp solutions (thesis chapter 5), written as PNG and SVG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLORS = {"J0": "0.4", "J1": "tab:blue", "J2": "tab:orange", "J3": "tab:green", "J4": "tab:red"}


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
            ax.step(t[:-1], tau, where="post", color=COLORS[obj], label=f"X{obj[1]}")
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
            ax.plot(t, f, color=COLORS[obj], marker=".", label=f"X{obj[1]}")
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
                            label=f"X{obj[1]}" if c == 0 else None)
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
