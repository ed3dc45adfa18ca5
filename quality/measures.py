"""Grasp quality indices (thesis 3.2, eq. 3.29-3.30).

``isotropy_index(G)`` (Q1): smallest over largest singular value of the grasp
matrix; where the grasp leaves a free motion (a zero singular value, e.g. the
rotation about the line through two hard contacts) the smallest non-zero one
is used, as the thesis does with sigma_5. ``uniformity_index(H)`` (Q2):
smallest over largest (non-zero) singular value of the hand Jacobian. Both are
dimensionless but depend on the length unit of the moment rows (metres here).
"""

from __future__ import annotations

import numpy as np


def _singular_values(m: np.ndarray, name: str) -> np.ndarray:
    m = np.asarray(m, float)
    if m.ndim != 2 or m.size == 0:
        raise ValueError(f"{name} must be a non-empty matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name} contains NaN or inf")
    return np.linalg.svd(m, compute_uv=False)


def isotropy_index(grasp_matrix: np.ndarray, rtol: float = 1e-9) -> float:
    """Q1 = sigma_min / sigma_max of G (eq. 3.29), sigma_min the smallest singular value
    above ``rtol * sigma_max``."""
    s = _singular_values(grasp_matrix, "grasp_matrix")
    if s[0] == 0:
        return 0.0
    nonzero = s[s > rtol * s[0]]
    return float(nonzero[-1] / s[0])


def uniformity_index(hand_jacobian: np.ndarray, rtol: float = 1e-9) -> float:
    """Q2 = sigma_min / sigma_max of H (eq. 3.30), sigma_min the smallest singular value above
    ``rtol * sigma_max``: two contacts on one rigid phalanx make H rank deficient (their
    relative velocity along the line joining them is zero), the same situation as Q1's."""
    s = _singular_values(hand_jacobian, "hand_jacobian")
    if s[0] == 0:
        return 0.0
    nonzero = s[s > rtol * s[0]]
    return float(nonzero[-1] / s[0])


def min_singular_value(grasp_matrix: np.ndarray) -> float:
    """sigma_min(G), SynGrasp's ``SGminSVG``: the smallest of the six singular values (zero
    where the grasp leaves a free motion). Units: those of G's rows (force rows
    dimensionless, moment rows in metres here)."""
    s = _singular_values(grasp_matrix, "grasp_matrix")
    return float(s[-1]) if s.size >= 6 else 0.0


def hand_object_jacobian(grasp_matrix: np.ndarray, hand_jacobian: np.ndarray) -> np.ndarray:
    """``H_O = (G G^T)^-1 G H`` (6 x n_joints): the object twist produced by joint velocities
    under rigid contact (``G^T nu_O = H nu``), as in SynGrasp (``HO``). Needs G of full row
    rank (raises where a free motion makes ``G G^T`` singular)."""
    G = np.asarray(grasp_matrix, float)
    H = np.asarray(hand_jacobian, float)
    _singular_values(G, "grasp_matrix")
    _singular_values(H, "hand_jacobian")
    if G.shape[1] != H.shape[0]:
        raise ValueError(f"G {G.shape} and H {H.shape} do not chain (G's columns are H's rows)")
    GGt = G @ G.T
    if np.linalg.matrix_rank(GGt, tol=1e-12 * max(np.abs(GGt).max(), 1e-300)) < G.shape[0]:
        raise ValueError("G G^T is singular: the grasp leaves a free object motion, H_O is undefined")
    return np.linalg.solve(GGt, G @ H)


def distance_to_singular_configuration(grasp_matrix: np.ndarray, hand_jacobian: np.ndarray) -> float:
    """sigma_min(H_O) (SynGrasp ``SGdistSingularConfiguration``), object twist per joint rate:
    m/s or rad/s per rad/s (mixed rows)."""
    return float(np.linalg.svd(hand_object_jacobian(grasp_matrix, hand_jacobian), compute_uv=False)[-1])


def manipulability_ellipsoid_volume(grasp_matrix: np.ndarray, hand_jacobian: np.ndarray) -> float:
    """``sqrt(det(H_O H_O^T))`` = product of the six singular values of H_O (SynGrasp
    ``SGmanipEllipsoidVolume`` with k = 1); units m^3 rad^3 / rad^6 s^0 (three translational and
    three rotational rows), i.e. the product is only comparable between grasps in one unit system."""
    return float(np.prod(np.linalg.svd(hand_object_jacobian(grasp_matrix, hand_jacobian), compute_uv=False)[:6]))


def uniformity_of_transformation(grasp_matrix: np.ndarray, hand_jacobian: np.ndarray) -> float:
    """SynGrasp's form ``sigma_max(H_O) / sigma_min(H_O)`` (>= 1, 1 best), not the thesis' Q2
    (``uniformity_index``, sigma_min/sigma_max of H itself)."""
    s = np.linalg.svd(hand_object_jacobian(grasp_matrix, hand_jacobian), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
