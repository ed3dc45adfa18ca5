"""Exact derivatives of a program whose constraints repeat one function at many nodes.

A DMOCC transcription evaluates the same discrete Euler-Lagrange residual at every
time node, on the variables of that node and its neighbours. Inlined into one SX
graph, CasADi forms the Hessian of the Lagrangian over the whole graph: for the
tip pinch 7 million instructions, 20 s to form and 68 ms to evaluate. Here the
derivatives are formed once per function instead, on its own arguments, and
assembled by one constant sparse map from the kernels' values (a few small
kernels, many calls), and so are the constraints themselves:

    g     = g_plain + sum_e  E_e  f(a_e)
    jac_g = J_plain + sum_e  E_e  J_f(a_e)      A_e
    H     = H_plain + sum_e  A_e^T  H_f(a_e, E_e^T lam_g)  A_e

for each call ``e`` of a function ``f`` with arguments ``a_e = A_e x + b_e`` (affine in
the variables ``x``, checked), rows placed by ``E_e``; ``f``, ``J_f`` and
``H_f = d^2 (l^T f) / da^2`` are formed once. ``f`` is called on the arguments as the
program wrote them, so ``g`` is the one graph's to the last digit. The rest of the
program (costs and constraints given as expressions) is three more kernels
(``*_plain``), formed by CasADi from its expressions.
The kernels are compiled to machine code when a C compiler is found
(:func:`dmocc.compiled.compile_functions`, cached on disk), else run on CasADi's
virtual machine; both give the same numbers.
"""

from __future__ import annotations

import functools
import hashlib

import casadi as ca
import numpy as np

from dmocc.compiled import compile_functions


def structured_derivatives(name: str, x: ca.SX, p: ca.SX, f: ca.SX, g_blocks: list, constraints: list
                           ) -> dict:
    """The constraints ``g(x, p)`` assembled the same way (``"g"``), and the ``ca.nlpsol``
    derivative options by plugin (see the module docstring): for IPOPT ``{"hess_lag": upper
    triangle, "jac_g": ...}``, for sqpmethod ``{"hess_lag": whole, "jac_fg": ...}``."""
    ng = sum(c.size for c in constraints)
    xp = ca.vertcat(x, p)
    plain = [ca.SX.zeros(c.size) if c.call else blk for c, blk in zip(constraints, g_blocks)]
    g_plain = ca.vertcat(*plain) if plain else ca.SX(0, 1)
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", ng)
    lagrangian = lam_f * f + ca.dot(lam_g, g_plain)

    functions: dict[str, ca.Function] = {}
    calls: dict[str, list] = {}
    for c in constraints:
        if not c.call:
            continue
        fn, args = c.call
        key = fn.name()
        if functions.setdefault(key, fn) is not fn:
            raise ValueError(f"two different constraint functions are named {key!r}")
        a = ca.vertcat(*[ca.vec(ca.SX(v)) for v in args])
        A = ca.jacobian(a, x)
        if ca.depends_on(A, xp) or ca.depends_on(a, p):
            raise ValueError(f"the arguments of {key!r} at {c.group} {c.label} must be affine in the variables "
                             f"and free of parameters")
        A_num = ca.evalf(A)
        b_num = ca.evalf(ca.substitute(a, x, ca.DM.zeros(x.shape)))
        calls.setdefault(key, []).append((A_num, b_num, c.offset, c.size, a))

    # the rest of the program (costs, constraints given as expressions): its value, Jacobian
    # and Hessian as three more kernels, named by a digest of what they are formed from
    plain_build = functools.lru_cache(maxsize=1)(lambda: (
        ca.Function("g_plain", [x, p], [g_plain]),
        ca.Function("jac_plain", [x, p], [ca.jacobian(g_plain, x)]),
        ca.Function("hess_plain", [x, p, lam_f, lam_g], [ca.hessian(lagrangian, x)[0]])))
    plain_digest = hashlib.sha1(ca.Function("plain", [x, p], [f, g_plain]).serialize().encode()).hexdigest()
    specs = [(f"{part}_plain", plain_digest, lambda i=i: plain_build()[i])
             for i, part in enumerate(("g", "jac", "hess"))]
    for key, fn in functions.items():
        digest = hashlib.sha1(fn.serialize().encode()).hexdigest()
        build = functools.lru_cache(maxsize=1)(lambda fn=fn: _kernels(fn))
        specs += [(f"{key}_{part}", digest, lambda b=build, i=i: b()[i])
                  for i, part in enumerate(("hess", "jac", "value"))]
    compiled = compile_functions(specs)
    X, P = ca.MX.sym("x", x.shape[0]), ca.MX.sym("p", p.shape[0])
    LF, LG = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    hess_plain, jac_plain, g_plain_fn = compiled["hess_plain"], compiled["jac_plain"], compiled["g_plain"]
    hess = _Scatter(x.shape[0], x.shape[0], upper=True)
    jac = _Scatter(ng, x.shape[0])
    value = _Scatter(ng, 1)
    hess.add_matrix(hess_plain.sparsity_out(0), hess_plain(X, P, LF, LG))
    jac.add_matrix(jac_plain.sparsity_out(0), jac_plain(X, P))
    value.add_matrix(g_plain_fn.sparsity_out(0), g_plain_fn(X, P))
    for key, items in calls.items():
        fn = functions[key]
        hess_k, jac_k, value_k = compiled[key + "_hess"], compiled[key + "_jac"], compiled[key + "_value"]
        m, na, nout = len(items), hess_k.size1_in(0), fn.size1_out(0)
        A_all = ca.DM(ca.vertcat(*[A for A, _, _, _, _ in items]))
        b_all = np.concatenate([np.asarray(b).ravel() for _, b, _, _, _ in items])
        args = ca.reshape(ca.mtimes(A_all, X) + b_all, na, m)
        # the values take the arguments as the program wrote them (T[0] / N, not T[0] * (1 / N)),
        # so that g has the one graph's last digits, on which IPOPT's path depends; the
        # derivatives keep A x + b, as they were measured with
        exact = ca.Function(f"{key}_args", [x], [ca.horzcat(*[a for *_, a in items])])(X)
        rows = np.concatenate([np.arange(o, o + s) for _, _, o, s, _ in items])
        lams = ca.reshape(LG[rows.tolist()], nout, m)
        h_all, j_all, v_all = hess_k.map(m)(args, lams), jac_k.map(m)(args), value_k.map(m)(exact)
        sp_h, sp_j = hess_k.sparsity_out(0), jac_k.sparsity_out(0)
        h_base, j_base, v_base = hess.add_values(h_all), jac.add_values(j_all), value.add_values(ca.densify(v_all))
        for e, (A, _, offset, _, _) in enumerate(items):
            placed = {i: [(offset + i, 1.0)] for i in range(nout)}
            A = _rows(A)
            hess.scatter(sp_h, h_base + e * sp_h.nnz(), A, A)
            jac.scatter(sp_j, j_base + e * sp_j.nnz(), placed, A)
            value.scatter(ca.Sparsity.dense(nout, 1), v_base + e * nout, placed, {0: [(0, 1.0)]})
    H, J, G = hess.assemble(), jac.assemble(), ca.densify(value.assemble())
    g_fast = ca.Function(f"{name}_g", [X, P], [G], ["x", "p"], ["g"])
    hess_lag = ca.Function(f"{name}_hess_lag", [X, P, LF, LG], [H], ["x", "p", "lam_f", "lam_g"],
                           ["triu_hess_gamma_x_x"])
    jac_g = ca.Function(f"{name}_jac_g", [X, P], [G, J], ["x", "p"], ["g", "jac_g_x"])
    # CasADi's sqpmethod takes the whole symmetric Hessian, and the objective's value and
    # gradient together with the constraint Jacobian
    hess_full = ca.Function(f"{name}_hess_lag_full", [X, P, LF, LG], [H + ca.triu(H, False).T],
                            ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    fg = ca.Function("fg", [x, p], [f, ca.gradient(f, x)])
    f_val, grad_f = fg(X, P)
    jac_fg = ca.Function(f"{name}_jac_fg", [X, P], [f_val, grad_f, G, J], ["x", "p"],
                         ["f", "grad_f_x", "g", "jac_g_x"])
    return {"g": g_fast, "kernels": compiled, "ipopt": {"hess_lag": hess_lag, "jac_g": jac_g},
            "sqpmethod": {"hess_lag": hess_full, "jac_fg": jac_fg}}


def _rows(A) -> dict[int, list[tuple[int, float]]]:
    """The nonzeros of a constant matrix by row: {row: [(column, value), ...]}."""
    A = ca.DM(A)
    sp = A.sparsity()
    rows, cols = sp.get_triplet()
    out: dict[int, list[tuple[int, float]]] = {}
    for r, c, v in zip(rows, cols, np.asarray(A.nonzeros())):
        out.setdefault(r, []).append((c, float(v)))
    return out


class _Scatter:
    """A sparse matrix assembled as one constant sparse map from value vectors:
    ``nonzeros = S @ vertcat(values)``, with entries ``S[k, i] = sum of the coefficients``
    by which value ``i`` lands on nonzero ``k`` (one evaluation: one sparse product)."""

    def __init__(self, n_rows: int, n_cols: int, upper: bool = False):
        self.shape, self.upper = (n_rows, n_cols), upper
        self.values: list[ca.MX] = []
        self.n_values = 0
        self.entries: dict[tuple[int, int], dict[int, float]] = {}

    def add_values(self, matrix: ca.MX) -> int:
        """Append the nonzeros of ``matrix``; returns the index of the first."""
        base = self.n_values
        self.values.append(ca.vec(matrix.nz[:]) if matrix.nnz() else ca.MX(0, 1))
        self.n_values += matrix.nnz()
        return base

    def add_matrix(self, sparsity: ca.Sparsity, matrix: ca.MX) -> None:
        """A matrix of the final shape, added as it is."""
        base = self.add_values(matrix)
        rows, cols = sparsity.get_triplet()
        for k, (r, c) in enumerate(zip(rows, cols)):
            self._add(r, c, base + k, 1.0)

    def scatter(self, sparsity: ca.Sparsity, base: int, left: dict, right: dict) -> None:
        """Values ``base ...`` with local ``sparsity``, placed as ``L^T local R`` where row i
        of L (R) is ``left[i]`` (``right[i]``): lists of (global index, coefficient)."""
        rows, cols = sparsity.get_triplet()
        for k, (i, j) in enumerate(zip(rows, cols)):
            for r, a in left.get(i, ()):
                for c, b in right.get(j, ()):
                    self._add(r, c, base + k, a * b)

    def _add(self, r: int, c: int, value: int, coefficient: float) -> None:
        if self.upper and r > c:
            return
        slot = self.entries.setdefault((r, c), {})
        slot[value] = slot.get(value, 0.0) + coefficient

    def assemble(self) -> ca.MX:
        keys = sorted(self.entries, key=lambda rc: (rc[1], rc[0]))  # column-major, as CasADi stores
        sp = ca.Sparsity.triplet(*self.shape, [r for r, _ in keys], [c for _, c in keys])
        rows, cols, vals = [], [], []
        for k, key in enumerate(keys):
            for i, coefficient in self.entries[key].items():
                rows.append(k)
                cols.append(i)
                vals.append(coefficient)
        S = ca.DM.triplet(rows, cols, ca.DM(vals), len(keys), self.n_values)
        return ca.MX(sp, ca.mtimes(S, ca.vertcat(*self.values)))


def _kernels(fn: ca.Function) -> tuple[ca.Function, ca.Function, ca.Function]:
    """``H_f(a, l) = d^2 (l^T f(a)) / da^2``, ``J_f(a) = df/da`` and ``f(a)`` on the stacked
    arguments."""
    parts = [ca.SX.sym(f"a{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
    a = ca.vertcat(*[ca.vec(v) for v in parts])
    out = ca.vec(fn(*parts))
    lam = ca.SX.sym("l", out.shape[0])
    hess = ca.Function(f"{fn.name()}_hess", [a, lam], [ca.hessian(ca.dot(lam, out), a)[0]])
    jac = ca.Function(f"{fn.name()}_jac", [a], [ca.jacobian(out, a)])
    return hess, jac, ca.Function(f"{fn.name()}_value", [a], [out])
