"""Feasibility polish: Newton projection of a near-optimal point onto the constraints.

On the grasping OCP the objectives J1-J4 are flat in many directions (J2 leaves the
forearm torques free, eq. 4.48; J4 depends on the closure posture only, eq. 4.50). Once
IPOPT has converged the objective and the multipliers, its steps keep sliding along
those flat valleys by 1e-4 to 1e-2, and the curvature of the DEL equations turns each
such step into a constraint violation of 1e-8 to 1e-5: the iterate stays optimal but
does not meet ``constr_viol_tol`` for hundreds of iterations (lateral pinch J4: the
objective final to eight digits at iteration 200 of 830).

``project`` takes such a point and applies Gauss-Newton steps of least Euclidean norm,

    min |dx|^2  s.t.  J_W dx = b_W - g_W(x),

over the working set W: the equality rows, and the inequality rows within ``margin`` of a
bound or beyond it (held at that bound), with the variables at their bounds fixed. From a
violation of 1e-5 it converges quadratically (two steps to 1e-12 on the lateral pinch); the
step is of the size of the violation, so the objective and the stationarity of the point
change by that order only.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


@dataclass(frozen=True)
class Polish:
    """The outcome of :func:`project`: the point, its largest violation, the steps taken."""

    x: np.ndarray
    violation: float
    steps: int


def project(x: np.ndarray, p: np.ndarray, jac_g: ca.Function, lbx: np.ndarray, ubx: np.ndarray,
            lbg: np.ndarray, ubg: np.ndarray, tol: float = 1e-11, max_steps: int = 12,
            margin: float = 1e-8, enough: float = 0.0) -> Polish:
    """Newton projection of ``x`` onto ``lbg <= g(x) <= ubg``, ``lbx <= x <= ubx`` (each
    step is clipped into the bounds; the violation counts both).

    ``jac_g(x, p)`` returns ``(g, dg/dx)`` (the form IPOPT takes). A step is kept only if it
    lowers the largest violation; otherwise it is damped, Levenberg-Marquardt fashion
    (``dx = J_W^T (J_W J_W^T + eps I)^-1 r`` with ``eps`` raised 100x), which keeps nearly
    dependent active rows from throwing the point off. Stops when the largest violation is
    below ``tol``, after ``max_steps`` Jacobian evaluations, or at the first step that does not
    lower a violation already below ``enough`` (on the grasping OCP such points stall at
    1e-10, where the rows' rounding is; the damped retries cost 0.4-0.9 s of a 4.5 s solve
    there); returns the best point."""

    def evaluate(x):
        g, J = jac_g(x, p)
        g = np.asarray(g).ravel()
        viol = max(float(np.max(np.maximum(lbg - g, g - ubg), initial=0.0)),
                   float(np.max(np.maximum(lbx - x, x - ubx), initial=0.0)))
        return g, J, viol if np.all(np.isfinite(g)) else np.inf

    raw = np.asarray(x, float)
    best = Polish(raw, evaluate(raw)[2], 0)  # IPOPT's point, whose bounds are relaxed by 1e-8
    x = np.clip(raw, lbx, ubx)
    g, J, viol = evaluate(x)
    eps, steps = 1e-12, 0
    while min(viol, best.violation) > tol and np.isfinite(viol) and steps < max_steps:
        if viol < best.violation:
            best = Polish(x, viol, steps)
        low, high = g < lbg + margin, g > ubg - margin
        rows = low | high
        residual = (np.where(low, lbg, ubg) - g)[rows]
        free = (x > lbx) & (x < ubx)  # the variables at a bound stay there
        A = sp.csc_matrix(J.sparse())[rows][:, free]
        m, n = A.shape
        kkt = sp.bmat([[sp.eye(n), A.T], [A, -eps * sp.eye(m)]], format="csc")
        dx = spla.spsolve(kkt, np.concatenate([np.zeros(n), residual]))[:n]
        steps += 1
        trial = x.copy()
        trial[free] += np.where(np.isfinite(dx), dx, 0.0)
        trial = np.clip(trial, lbx, ubx)
        g_t, J_t, viol_t = evaluate(trial)
        if viol_t < viol:
            x, g, J, viol, eps = trial, g_t, J_t, viol_t, max(eps / 10, 1e-12)
        elif viol <= enough:
            break
        else:
            eps *= 100
    return Polish(x, viol, steps) if viol < best.violation else best
