"""Grasp wrench space, force closure and grasp force optimisation.

The friction cone of a contact is linearised by ``edges`` unit force vectors on
its surface (an inscribed polygonal cone, so every force it admits satisfies the
exact cone of eq. 3.17)::

    f_j = n + mu (cos(2 pi j / m) t1 + sin(2 pi j / m) t2),   j = 0 .. m-1

with ``n`` the unit normal pointing into the object (the direction a digit
pushes) and ``t1`` the tangent towards the object centre (towards the next contact
where the normal passes through the centre), so that the polygon moves with the
grasp and no measure depends on the world frame. Each edge gives a *primitive wrench* ``w_j = [f_j ; (r x f_j) / L]``
about the object centre, ``r`` from the centre to the contact. A soft contact
(eq. 3.20) adds the torsional moment: its primitives are the edges combined
with ``+-gamma n`` (``gamma`` the torsional friction coefficient, in metres), the
extreme rays of ``{|f_t| <= mu f_n, |m_n| <= gamma f_n}``. A point contact
without friction (PwoF) has the single primitive ``[n ; (r x n) / L]``.

``L`` is the length scale of the moment rows (``length_scale``, metres). The
default is the largest distance from the centre to a contact, so that forces and
moments are both "per unit normal force" and the measures do not depend on the
unit of length or on the size of the object (Ferrari & Canny 1992 and
Roa & Suarez 2015, "Grasp quality measures: review and performance", Auton.
Robots 38:65-88, sec. 3.3). Pass ``length_scale=1.0`` for moments in N m.

Measures (all dimensionless with the default scale):
    ferrari_canny (eps, the largest ball about the origin inside the GWS):
        "L1":   GWS = ConvexHull(union of all primitives)    (sum of normal forces <= 1)
        "Linf": GWS = ConvexHull(Minkowski sum over contacts of their primitives)
                                                           (each normal force <= 1)
    gws_volume: 6-volume of the L1 GWS
    epsilon_of: the same ball for any set of primitive wrenches (e.g. planar, 3 rows)
force_closure (force_closure_of for any set of wrenches)
    an LP: ``max t`` s.t. ``W a = 0, sum a = 1, a_i >= t``; the grasp is force closure
    iff ``rank W = 6`` and ``t > 0`` (the primitives positively span R^6).
optimal_contact_forces
    the QP ``min |f|^2`` over the linearised cones such that the contact wrenches
    balance a given external wrench.
The force-closure LP is solved with HiGHS (scipy), the QP with ProxQP (proxsuite, dense backend).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import proxsuite
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

_MODELS = ("pwof", "hard", "soft")


@dataclass(frozen=True)
class ContactSet:
    """Validated contacts: points and inward unit normals (n_c x 3, m), the object centre (3,)."""

    points: np.ndarray
    normals: np.ndarray
    centre: np.ndarray
    model: str
    mu: float
    torsional_friction: float
    edges: int


def contact_set(points, normals, centre, model: str = "hard", mu: float = 0.7, edges: int = 8,
                torsional_friction: float = 0.0) -> ContactSet:
    """Check and normalise the description of a grasp (raises ``ValueError`` naming the culprit)."""
    if model not in _MODELS:
        raise ValueError(f"contact model must be one of {_MODELS}, not {model!r}")
    pts = np.asarray(points, float)
    nrm = np.asarray(normals, float)
    c = np.asarray(centre, float)
    if pts.ndim != 2 or pts.shape[1:] != (3,):
        raise ValueError(f"points must be (n_c, 3), got shape {pts.shape}")
    if pts.shape[0] == 0:
        raise ValueError("a grasp needs at least one contact")
    if nrm.shape != pts.shape:
        raise ValueError(f"normals must have the shape of points {pts.shape}, got {nrm.shape}")
    if c.shape != (3,):
        raise ValueError(f"centre must be (3,), got shape {c.shape}")
    for name, a in (("points", pts), ("normals", nrm), ("centre", c)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or inf")
    norms = np.linalg.norm(nrm, axis=1)
    if np.any(norms < 1e-12):
        raise ValueError(f"normal of contact {int(np.argmin(norms))} is zero")
    if not np.isfinite(mu) or mu < 0:
        raise ValueError(f"friction coefficient mu must be >= 0, got {mu}")
    if not np.isfinite(torsional_friction) or torsional_friction < 0:
        raise ValueError(f"torsional friction must be >= 0, got {torsional_friction}")
    if int(edges) != edges or edges < 3:
        raise ValueError(f"a linearised friction cone needs at least 3 edges, got {edges}")
    return ContactSet(pts, nrm / norms[:, None], c, model, float(mu), float(torsional_friction), int(edges))


def _tangents(n: np.ndarray, reference: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Tangent pair (t1, t2, n right-handed) with t1 along the part of ``reference`` in the
    tangent plane; a fixed world axis only where there is no usable reference."""
    t1 = np.zeros(3) if reference is None else reference - np.dot(reference, n) * n
    if np.linalg.norm(t1) < 1e-9 * max(1.0, np.linalg.norm(reference) if reference is not None else 1.0):
        t1 = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
    t1 = t1 / np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def cone_edges(normal: np.ndarray, mu: float, edges: int = 8, reference: np.ndarray | None = None) -> np.ndarray:
    """The ``edges`` unit-normal-force generators of the linearised cone (edges x 3), the
    first edge leaning towards ``reference`` (a direction; see ``primitive_wrenches``)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    t1, t2 = _tangents(n, None if reference is None else np.asarray(reference, float))
    ang = 2 * np.pi * np.arange(edges) / edges
    return n + mu * (np.cos(ang)[:, None] * t1 + np.sin(ang)[:, None] * t2)


def _default_length_scale(cs: ContactSet) -> float:
    r = float(np.max(np.linalg.norm(cs.points - cs.centre, axis=1)))
    return r if r > 0 else 1.0


def primitive_wrenches(points, normals, centre, model: str = "hard", mu: float = 0.7, edges: int = 8,
                       torsional_friction: float = 0.0, length_scale: float | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Primitive contact wrenches (6 x k) and the contact each belongs to (k,).

    See the module docstring for the cone linearisation and ``length_scale``."""
    cs = contact_set(points, normals, centre, model, mu, edges, torsional_friction)
    return _primitives(cs, length_scale)


def _primitives(cs: ContactSet, length_scale: float | None) -> tuple[np.ndarray, np.ndarray]:
    L = _default_length_scale(cs) if length_scale is None else float(length_scale)
    if not L > 0:
        raise ValueError(f"length_scale must be > 0, got {length_scale}")
    cols, owner = [], []
    for i, (x, n) in enumerate(zip(cs.points, cs.normals)):
        r = x - cs.centre
        forces = n[None, :] if cs.model == "pwof" else cone_edges(n, cs.mu, cs.edges, _reference(cs, i))
        for f in forces:
            m = np.cross(r, f)
            if cs.model == "soft":
                for s in (1.0, -1.0):
                    cols.append(np.concatenate([f, (m + s * cs.torsional_friction * n) / L]))
                    owner.append(i)
            else:
                cols.append(np.concatenate([f, m / L]))
                owner.append(i)
    return np.array(cols).T, np.array(owner)


def _reference(cs: ContactSet, i: int) -> np.ndarray:
    """Direction that orients contact i's polygon: towards the centre, or, where the normal
    passes through the centre, towards the next contact (so the linearisation moves with the
    grasp and the measures do not depend on the world frame)."""
    x, n = cs.points[i], cs.normals[i]
    v = cs.centre - x
    scale = max(float(np.linalg.norm(v)), 1e-300)
    if np.linalg.norm(v - np.dot(v, n) * n) > 1e-9 * scale or cs.points.shape[0] == 1:
        return v
    return cs.points[(i + 1) % cs.points.shape[0]] - x


def _hull(points: np.ndarray) -> ConvexHull | None:
    """Convex hull of the rows of ``points`` in R^d, or None where they do not span R^d."""
    d = points.shape[1]
    if points.shape[0] < d + 1 or np.linalg.matrix_rank(points - points.mean(axis=0), tol=1e-10) < d:
        return None
    try:
        return ConvexHull(points)
    except QhullError:
        return None


def _minkowski_vertices(w: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """Vertices of the Minkowski sum over contacts of their primitive sets (rows)."""
    d = w.shape[0]
    total = np.zeros((1, d))
    for i in np.unique(owner):
        total = (total[:, None, :] + w[:, owner == i].T[None, :, :]).reshape(-1, d)
        hull = _hull(total)
        if hull is not None:
            total = total[hull.vertices]
    return total


def epsilon_of(wrenches: np.ndarray) -> float:
    """Radius of the largest ball about the origin inside the convex hull of the columns of
    ``wrenches`` (d x k, any d: 3 for planar grasps), zero when the origin is not interior."""
    w = _finite_matrix(wrenches)
    hull = _hull(w.T)
    if hull is None:
        return 0.0
    # facets: a . x + b <= 0 inside with |a| = 1, so the origin's distance to a facet is -b
    return max(0.0, float(np.min(-hull.equations[:, -1])))


def ferrari_canny(points, normals, centre, model: str = "hard", mu: float = 0.7, edges: int = 8,
                  torsional_friction: float = 0.0, norm: str = "L1", length_scale: float | None = None) -> float:
    """Ferrari-Canny epsilon: radius of the largest ball about the origin inside the grasp
    wrench space ("L1": hull of the union of the primitives, "Linf": hull of their Minkowski
    sum over contacts). Zero when the grasp is not force closure (e.g. two hard contacts,
    which leave the spin about their line free). Wrench units: unit normal force, moments
    divided by ``length_scale``."""
    cs = contact_set(points, normals, centre, model, mu, edges, torsional_friction)
    w, owner = _primitives(cs, length_scale)
    if norm == "L1":
        return epsilon_of(w)
    if norm == "Linf":
        return epsilon_of(_minkowski_vertices(w, owner).T)
    raise ValueError(f"norm must be 'L1' or 'Linf', not {norm!r}")


def gws_volume(points, normals, centre, model: str = "hard", mu: float = 0.7, edges: int = 8,
               torsional_friction: float = 0.0, length_scale: float | None = None) -> float:
    """Six-dimensional volume of the L1 grasp wrench space (0 where it is flat)."""
    cs = contact_set(points, normals, centre, model, mu, edges, torsional_friction)
    w, _ = _primitives(cs, length_scale)
    hull = _hull(w.T)
    return 0.0 if hull is None else float(hull.volume)


def _proxqp(H, g, A, b, C, lo, up, eps: float = 1e-10, max_iter: int = 10000):
    n = H.shape[0]
    qp = proxsuite.proxqp.dense.QP(n, A.shape[0], C.shape[0])
    qp.settings.eps_abs = eps
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = max_iter
    qp.settings.verbose = False
    qp.init(H, g, A, b, C, lo, up)
    qp.solve()
    return qp.results


def force_closure(points, normals, centre, model: str = "hard", mu: float = 0.7, edges: int = 8,
                  torsional_friction: float = 0.0) -> bool:
    """True when the contacts can resist every external wrench (linearised cones); see
    ``force_closure_of``."""
    cs = contact_set(points, normals, centre, model, mu, edges, torsional_friction)
    return force_closure_of(_primitives(cs, None)[0])


def force_closure_of(wrenches: np.ndarray, tol: float = 1e-7) -> bool:
    """Whether the columns of ``wrenches`` (d x k) positively span R^d.

    LP (HiGHS, ``scipy.optimize.linprog``): ``max t`` over ``a in R^k`` with ``W a = 0``,
    ``sum a = 1``, ``a_i >= t``, ``t <= 1``; positive span iff ``rank W = d`` and
    ``t > tol / k``."""
    w = _finite_matrix(wrenches)
    d, k = w.shape
    if np.linalg.matrix_rank(w, tol=1e-10) < d:
        return False
    cost = np.zeros(k + 1)  # (a, t)
    cost[-1] = -1.0
    a_eq = np.vstack([np.hstack([w, np.zeros((d, 1))]), np.concatenate([np.ones(k), [0.0]])[None, :]])
    b_eq = np.concatenate([np.zeros(d), [1.0]])
    a_ub = np.hstack([-np.eye(k), np.ones((k, 1))])  # t - a_i <= 0
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(k), A_eq=a_eq, b_eq=b_eq,
                  bounds=[(None, None)] * k + [(-1.0, 1.0)], method="highs")
    if res.status == 2:  # no a in null(W) sums to 1, so none is positive: no positive span
        return False
    if res.status != 0:
        raise RuntimeError(f"force-closure LP not solved by HiGHS: {res.message}")
    return bool(res.x[-1] > tol / k)


def _finite_matrix(wrenches) -> np.ndarray:
    w = np.asarray(wrenches, float)
    if w.ndim != 2 or w.size == 0:
        raise ValueError(f"wrenches must be a non-empty (d, k) matrix, got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("wrenches contain NaN or inf")
    return w


@dataclass(frozen=True)
class ContactForces:
    """Result of ``optimal_contact_forces``: forces by each digit on the object (n_c x 3, N),
    torsional moments about the normals (n_c,, N m; zero unless soft), whether they balance
    the external wrench within the linearised cones, and the wrench residual (N, N m)."""

    forces: np.ndarray
    torsion: np.ndarray
    feasible: bool
    residual: float
    status: str


def optimal_contact_forces(points, normals, centre, external_wrench, model: str = "hard", mu: float = 0.7,
                           edges: int = 8, torsional_friction: float = 0.0, tol: float = 1e-7) -> ContactForces:
    """Smallest contact forces (``min sum |f_i|^2 + |m_i|^2``, QP with ProxQP) inside the
    linearised friction cones whose wrench on the object cancels ``external_wrench``
    ``(force (N), moment about the centre (N m))``, e.g. ``[0, 0, -m g, 0, 0, 0]`` for gravity."""
    cs = contact_set(points, normals, centre, model, mu, edges, torsional_friction)
    w_ext = np.asarray(external_wrench, float)
    if w_ext.shape != (6,) or not np.all(np.isfinite(w_ext)):
        raise ValueError(f"external_wrench must be 6 finite numbers, got {external_wrench!r}")
    w, owner = _primitives(cs, 1.0)  # moments in N m
    k = w.shape[1]
    # generator coefficients beta >= 0; the contact force of contact i is sum_j beta_j f_j
    # and its torsion the normal component of the moment minus that of r x f
    E = np.zeros((4 * cs.points.shape[0], k))
    for j in range(k):
        i = owner[j]
        r = cs.points[i] - cs.centre
        f = w[:3, j]
        E[3 * i:3 * i + 3, j] = f
        E[3 * cs.points.shape[0] + i, j] = np.dot(w[3:, j] - np.cross(r, f), cs.normals[i])
    H = E.T @ E + 1e-12 * np.eye(k)
    res = _proxqp(H, np.zeros(k), w, -w_ext, np.eye(k), np.zeros(k), np.full(k, 1e20))
    beta = np.maximum(res.x, 0.0)
    residual = float(np.linalg.norm(w @ beta + w_ext))
    scale = max(1.0, float(np.linalg.norm(w_ext)))
    solved = res.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    fe = E @ beta
    nc = cs.points.shape[0]
    return ContactForces(fe[:3 * nc].reshape(nc, 3), fe[3 * nc:], bool(solved and residual <= tol * scale),
                         residual, str(res.info.status).split(".")[-1])
