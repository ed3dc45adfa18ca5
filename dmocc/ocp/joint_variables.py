"""The joint angles and torques of the grasping OCP: one variable block each, or with a
synergy-driven reach (scenario ``[synergies]``, thesis ch. 6):

- postural synergies (``kinematics = "synergies"``, eq. 6.2-6.3, 6.9): at the synergy nodes
  the fingers' joint angles are ``theta_start + B_z z_n`` of the amplitudes ``z_n``;
- synergistic actuation (``actuation = "synergies"``, the outlook of thesis 7 after
  [GBPM11]): at the actuation nodes the fingers' torques are ``tau_hold + S_tau sigma_n`` of
  ``n_z`` synergy torques ``sigma_n`` (N m) about the torques ``tau_hold`` that hold the start
  posture against gravity (``GraspProblem.holding_torque``: without them the synergies cannot
  hold the hand still at its start, and the fingers set off at t = 0 faster than any step
  resolves), with ``S_tau = B_z``: by virtual work the generalised
  force along an amplitude ``z_i`` of torques ``B_z sigma`` is ``(B_z^T B_z sigma)_i``, so the
  synergy torques drive the same coordinated motions the postural synergies span. A finger
  joint the synergies do not move keeps its own torque: the thumb's MCP abduction (no row of
  Santello's matrix) and the middle finger's (a row of zeros, SynGrasp's reference of abduction).

The entries the synergies set are not variables of the program; their bounds (joint limits,
torque bounds) become linear constraints. Free functions of a
:class:`dmocc.ocp.problem.GraspProblem`: ``problem.synergy_basis`` (nu, n_z),
``problem.synergy_nodes`` (the postural nodes) and ``problem.actuation_nodes``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

# block names of the program
AMPLITUDES, SYNERGY_TORQUES = "synergy amplitudes", "synergy torques"
TORQUE_BOUNDS_GROUP = "torque bounds (synergies)"


def synergy_mask(problem) -> np.ndarray:
    """(N+1, nu) bool: the joint angles the synergy amplitudes set (the fingers at the
    synergy nodes); all False without postural synergies."""
    mask = np.zeros((problem.N + 1, problem.model.nu), bool)
    if problem.synergy_basis is not None:
        mask[np.ix_(problem.synergy_nodes, ~problem.arm)] = True
    return mask


def actuated_joints(problem) -> np.ndarray:
    """The joints the synergy torques drive: the fingers' joints with a nonzero row in ``B_z``."""
    return np.where(~problem.arm & np.any(problem.synergy_basis != 0.0, axis=1))[0]


def torque_mask(problem) -> np.ndarray:
    """(N+1, nu) bool: the torques the synergy torques set (the actuated joints at the
    actuation nodes); all False without synergistic actuation."""
    mask = np.zeros((problem.N + 1, problem.model.nu), bool)
    if problem.synergy_basis is not None and len(problem.actuation_nodes):
        mask[np.ix_(problem.actuation_nodes, actuated_joints(problem))] = True
    return mask


def _with_synergies(problem, prog, name: str, mask: np.ndarray, lower, upper, block: str, nodes: list,
                    joints: np.ndarray, offset: np.ndarray, group: str) -> ca.SX:
    """An (N+1, nu) SX matrix: the free entries (block ``name``, in node order, bounded by
    ``lower``/``upper`` where ``mask`` is False) and, at ``nodes``, ``offset + B_z a_n`` of
    the synergy values ``a_n`` (block ``block``) at ``joints``, whose bounds are the rows of
    ``group`` (``lower``/``upper`` at those entries, or +-inf to be set later)."""
    free = prog.new_variables(name, (int((~mask).sum()),), lower[~mask], upper[~mask])
    amounts = prog.new_variables(block, (len(nodes), problem.synergy_basis.shape[1]))
    out = ca.SX(*mask.shape)
    at = 0
    for n in range(mask.shape[0]):
        for j in range(mask.shape[1]):
            if not mask[n, j]:
                out[n, j] = free[at]
                at += 1
    basis = ca.DM(problem.synergy_basis[joints])
    for i, n in enumerate(nodes):
        row = ca.DM(offset[joints]) + basis @ amounts[i, :].T
        for c, j in enumerate(joints):
            out[n, j] = row[c]
        prog.add_constraint(row, lower[n, joints], upper[n, joints], group=group, label=f"node {n}")
    return out


def joint_angles(problem, prog, lower: np.ndarray, upper: np.ndarray):
    """The joint angles ``theta`` (N+1, nu) of the program: a variable block, or with
    postural synergies the free entries (block "theta", the others in node order) and, at the
    synergy nodes, ``theta_start + B_z z_n`` of the amplitudes (block "synergy amplitudes", one
    row per synergy node), their joint limits as constraints. The program then has
    ``(nu - 6 - n_z)`` fewer variables per synergy node (the wrist's 6 stay)."""
    mask = synergy_mask(problem)
    if not mask.any():
        return prog.new_variables("theta", (problem.N + 1, problem.model.nu), lower, upper)
    return _with_synergies(problem, prog, "theta", mask, lower, upper, AMPLITUDES, problem.synergy_nodes,
                           np.where(~problem.arm)[0], problem.theta_start, "joint limits (synergies)")


def joint_torques(problem, prog):
    """The joint torques ``tau`` (N+1, nu) of the program: a variable block, or with
    synergistic actuation the free entries (block "tau") and, at the actuation nodes, the
    actuated joints' ``tau_hold + B_z sigma_n`` (block "synergy torques", one row per node), whose
    torque bounds are the rows of :data:`TORQUE_BOUNDS_GROUP`; all torque bounds are set by
    :func:`set_torque_bounds` (``GraspProblem.pose_numbers``)."""
    shape = (problem.N + 1, problem.model.nu)
    mask = torque_mask(problem)
    if not mask.any():
        return prog.new_variables("tau", shape)
    unbounded = np.full(shape, np.inf)
    return _with_synergies(problem, prog, "tau", mask, -unbounded, unbounded, SYNERGY_TORQUES,
                           problem.actuation_nodes, actuated_joints(problem), problem.holding_torque,
                           TORQUE_BOUNDS_GROUP)


def set_torque_bounds(problem, bounds: np.ndarray) -> None:
    """Bounds ``+-bounds`` (nu,) on every torque: on the free entries of block "tau", and on
    the synergy-set ones as the rows of :data:`TORQUE_BOUNDS_GROUP`."""
    prog, mask = problem.program, torque_mask(problem)
    tmax = np.tile(bounds, (problem.N + 1, 1))
    if not mask.any():
        prog.set_bounds("tau", -tmax, tmax)
        return
    prog.set_bounds("tau", -tmax[~mask], tmax[~mask])
    row = bounds[actuated_joints(problem)]  # every actuation node's row
    prog.set_constraint_bounds(TORQUE_BOUNDS_GROUP, -row, row)


def _synergy_sets(problem):
    """Per synergy-set block: the full name, the block of the synergy values, the mask, the
    offset (the start posture; the torques that hold it) and the joints the basis rows are taken for."""
    if problem.synergy_basis is None:
        return []
    return [("theta", AMPLITUDES, synergy_mask(problem), problem.theta_start, np.where(~problem.arm)[0]),
            ("tau", SYNERGY_TORQUES, torque_mask(problem), problem.holding_torque, actuated_joints(problem))]


def pack(problem, values: dict[str, np.ndarray]) -> np.ndarray:
    """The program's flat vector of named values (a guess or a solution; missing names from
    the program's stored guess). Full joint angles ``theta`` and torques ``tau`` (N+1, nu) are
    split into the free entries and the synergy amplitudes (torques) that fit the synergy-set
    entries best (least squares; exactly, for values in the synergy subspace)."""
    values = dict(values)
    for name, block, mask, offset, joints in _synergy_sets(problem):
        if not mask.any() or name not in values or np.shape(values[name]) != mask.shape:
            continue
        full = np.asarray(values[name], float)
        nodes = np.where(mask.any(axis=1))[0]
        fit = np.linalg.lstsq(problem.synergy_basis[joints], (full[nodes][:, joints] - offset[joints]).T, rcond=None)[0]
        values[name], values[block] = full[~mask], fit.T
    return problem.program.pack(values)


def full_values(problem, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The solution's named values with ``theta`` and ``tau`` as full (N+1, nu) arrays (with
    synergies: the free entries and the synergy-set ones)."""
    values = dict(values)
    for name, block, mask, offset, joints in _synergy_sets(problem):
        if not mask.any():
            continue
        full = np.empty(mask.shape)
        full[~mask] = np.ravel(values[name])
        nodes = np.where(mask.any(axis=1))[0]
        amount = np.asarray(values[block], float).reshape(len(nodes), -1)
        full[np.ix_(nodes, joints)] = offset[joints] + amount @ problem.synergy_basis[joints].T
        values[name] = full
    return values
