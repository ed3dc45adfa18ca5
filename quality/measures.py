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
