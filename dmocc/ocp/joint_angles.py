"""The joint angles of the grasping OCP: one variable block, or with a synergy-driven reach
(thesis eq. 6.2-6.3, 6.9; scenario ``[synergies]``) the free entries and the synergy
amplitudes ``z_n`` that set the fingers at the synergy nodes, ``theta_start + B_z z_n``.
Free functions of a :class:`dmocc.ocp.problem.GraspProblem`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def synergy_mask(problem) -> np.ndarray:
    """(N+1, nu) bool: the joint angles the synergy amplitudes set (the fingers at the
    synergy nodes); all False without synergies."""
    mask = np.zeros((problem.N + 1, problem.model.nu), bool)
    if problem.synergy_basis is not None:
        mask[np.ix_(problem.synergy_nodes, ~problem.arm)] = True
    return mask


def joint_angles(problem, prog, lower: np.ndarray, upper: np.ndarray):
    """The joint angles ``theta`` (N+1, nu) of the program: a variable block, or with
    synergies the free entries (block "theta", the others in node order) and, at the synergy
    nodes, ``theta_start + B_z z_n`` of the amplitudes (block "synergy amplitudes", one row
    per synergy node), their joint limits as constraints. The program then has
    ``(nu - 6 - n_z)`` fewer variables per synergy node (the wrist's 6 stay)."""
    mask = synergy_mask(problem)
    if not mask.any():
        return prog.new_variables("theta", (problem.N + 1, problem.model.nu), lower, upper)
    free = prog.new_variables("theta", (int((~mask).sum()),), lower[~mask], upper[~mask])
    n_z = problem.synergy_basis.shape[1]
    z = prog.new_variables("synergy amplitudes", (len(problem.synergy_nodes), n_z))
    fingers = np.where(~problem.arm)[0]
    basis = ca.DM(problem.synergy_basis[fingers])
    theta = ca.SX(problem.N + 1, problem.model.nu)
    at = 0
    for n in range(problem.N + 1):
        for j in range(problem.model.nu):
            if not mask[n, j]:
                theta[n, j] = free[at]
                at += 1
    for i, n in enumerate(problem.synergy_nodes):
        row = ca.DM(problem.theta_start[fingers]) + basis @ z[i, :].T
        for c, j in enumerate(fingers):
            theta[n, j] = row[c]
        prog.add_constraint(row, lower[n, fingers], upper[n, fingers], group="joint limits (synergies)",
                            label=f"node {n}")
    return theta


def pack(problem, values: dict[str, np.ndarray]) -> np.ndarray:
    """The program's flat vector of named values (a guess or a solution; missing names from
    the program's stored guess). With synergies, full joint angles ``theta`` (N+1, nu) are
    split into the free entries and the amplitudes that fit the synergy nodes' finger angles
    best (least squares; exactly, for angles of the synergy subspace)."""
    mask = synergy_mask(problem)
    if not mask.any() or "theta" not in values or np.shape(values["theta"]) != mask.shape:
        return problem.program.pack(values)
    theta = np.asarray(values["theta"], float)
    fingers = np.where(~problem.arm)[0]
    amplitudes = np.linalg.lstsq(problem.synergy_basis[fingers],
                                 (theta[problem.synergy_nodes][:, fingers] - problem.theta_start[fingers]).T, rcond=None)[0]
    return problem.program.pack({**values, "theta": theta[~mask], "synergy amplitudes": amplitudes.T})


def full_values(problem, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The solution's named values with ``theta`` as the full (N+1, nu) joint angles (with
    synergies: the free entries and the synergy nodes' ``theta_start + B_z z_n``)."""
    mask = synergy_mask(problem)
    if not mask.any():
        return dict(values)
    theta = np.empty(mask.shape)
    theta[~mask] = np.ravel(values["theta"])
    fingers = np.where(~problem.arm)[0]
    z = np.asarray(values["synergy amplitudes"], float).reshape(len(problem.synergy_nodes), -1)
    theta[np.ix_(problem.synergy_nodes, fingers)] = problem.theta_start[fingers] + z @ problem.synergy_basis[fingers].T
    return {**values, "theta": theta}
