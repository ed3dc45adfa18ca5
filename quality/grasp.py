"""Grasp matrix and hand Jacobian (thesis 3.1.5, eq. 3.26-3.28).

From the contact constraints ``g_C(q, q_O)`` of a closed grasp (rows: 3 per
hard contact, 4 per soft contact, 1 per PwoF contact), with ``P`` and ``P_O``
the null-space matrices of hand and object:

    H = (dg_C/dq) P          (eq. 3.27, p n_c x nu)
    G = -((dg_C/dq_O) P_O)^T (eq. 3.28, 6 x p n_c)

so that ``H nu = G^T nu_O`` on the closed grasp. ``grasp_matrix_from_contacts``
gives the textbook form from contact points, normals and the object centre
(force rows then moment rows per contact, moments about the centre).
"""

from __future__ import annotations

import numpy as np

_ROWS = {"pwof": 1, "hard": 3, "soft": 4}


def _check(name: str, a: np.ndarray, ndim: int) -> np.ndarray:
    a = np.asarray(a, float)
    if a.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf")
    return a


def grasp_matrix(contact_jacobian_object: np.ndarray, object_null_space: np.ndarray) -> np.ndarray:
    """Eq. 3.28: ``G = -(G_C^O P_O)^T`` from the object part of the contact constraint
    Jacobian (``p n_c x 12``) and the object's null-space matrix (``12 x 6``)."""
    go = _check("contact_jacobian_object", contact_jacobian_object, 2)
    po = _check("object_null_space", object_null_space, 2)
    if go.shape[1] != po.shape[0]:
        raise ValueError(f"shapes {go.shape} and {po.shape} do not chain")
    return -(go @ po).T


def hand_jacobian(contact_jacobian_hand: np.ndarray, null_space: np.ndarray) -> np.ndarray:
    """Eq. 3.27: ``H = G_C P`` from the hand part of the contact constraint Jacobian
    (``p n_c x nq``) and the hand's null-space matrix (``nq x nu``)."""
    gq = _check("contact_jacobian_hand", contact_jacobian_hand, 2)
    p = _check("null_space", null_space, 2)
    if gq.shape[1] != p.shape[0]:
        raise ValueError(f"shapes {gq.shape} and {p.shape} do not chain")
    return gq @ p


def grasp_matrix_from_contacts(points, normals, centre, model: str = "hard") -> np.ndarray:
    """Textbook grasp matrix (6 x p n_c) for contacts at ``points`` (n_c x 3, m) with
    normals ``normals`` (n_c x 3, pointing into the object or out: only the soft
    moment row uses them) about the object ``centre`` (3,). Hard: the unit forces
    along x, y, z per contact; soft: plus the unit moment about the normal; PwoF: the
    unit force along the normal."""
    if model not in _ROWS:
        raise ValueError(f"contact model must be one of {sorted(_ROWS)}, not {model!r}")
    pts = _check("points", points, 2)
    nrm = _check("normals", normals, 2)
    c = _check("centre", centre, 1)
    if pts.shape[0] == 0:
        raise ValueError("a grasp needs at least one contact")
    if pts.shape != nrm.shape or pts.shape[1] != 3:
        raise ValueError(f"points and normals must both be (n_c, 3), got {pts.shape} and {nrm.shape}")
    cols = []
    for x, n in zip(pts, nrm):
        n = n / np.linalg.norm(n)
        r = x - c
        if model == "pwof":
            cols.append(np.concatenate([n, np.cross(r, n)])[:, None])
            continue
        block = np.vstack([np.eye(3), np.array([np.cross(r, e) for e in np.eye(3)]).T])
        cols.append(block)
        if model == "soft":
            cols.append(np.concatenate([np.zeros(3), n])[:, None])
    return np.hstack(cols)
