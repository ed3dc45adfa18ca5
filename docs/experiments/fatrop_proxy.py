"""A proxy of the grasping OCP's stage coupling, solved by IPOPT (MUMPS) node by node and by
fatrop (a Riccati recursion) on its stage-wise lifting; time per iteration outside the
function evaluations (issue 28; results in docs/2026-12-24-kkt-fatrop-and-background-builds.md).

Node k has ``nv`` variables; its ``neq`` equality and ``nin`` inequality rows touch the
variables of nodes k-2..k and ``NG`` globals, as the DEL rows (three nodes) and the phase
durations and contact points do. Lifted for fatrop, stage k's state carries nodes k-2, k-1
and the globals (``2 nv + NG``), its control is node k, and the dynamics are the shift.

    python docs/experiments/fatrop_proxy.py --nodes 60 --nv 36 --neq 23 --nin 90 --density 0.1
"""

import argparse
import time

import casadi as ca
import numpy as np

NG, WINDOW = 15, 2

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--nodes", type=int, default=60)
parser.add_argument("--nv", type=int, default=36, help="variables per node")
parser.add_argument("--neq", type=int, default=23, help="equality rows per node")
parser.add_argument("--nin", type=int, default=90, help="inequality rows per node")
parser.add_argument("--density", type=float, default=0.1, help="share of a window's variables an equality row touches")
parser.add_argument("--repeats", type=int, default=4)
args = parser.parse_args()
N, nv = args.nodes, args.nv
rng = np.random.default_rng(0)
nz = (WINDOW + 1) * nv + NG
A = [rng.standard_normal((args.neq, nz)) * (rng.random((args.neq, nz)) < args.density) for _ in range(N + 1)]
C = [rng.standard_normal((args.nin, nz)) * (rng.random((args.nin, nz)) < 6.0 / nz) for _ in range(N + 1)]


def rows(k, z):
    """Node k's rows on its window z = (v_k-2, v_k-1, v_k, globals): equalities, inequalities in [-1, 1]."""
    return (ca.mtimes(A[k], z) + 0.1 * ca.sin(ca.mtimes(A[k][:, ::-1], z)) - 0.01,
            ca.mtimes(C[k], z) + 0.05 * ca.mtimes(C[k], z) ** 2)


def cost(z):
    return ca.sumsqr(z[-NG - nv:-NG] - 0.1) + 1e-2 * ca.sumsqr(ca.sin(z))


def add_rows(k, z, cons, lb, ub):
    eq, ineq = rows(k, z)
    cons += [eq, ineq]
    lb += [0.0] * args.neq + [-1.0] * args.nin
    ub += [0.0] * args.neq + [1.0] * args.nin
    return cost(z)


def node_wise():
    g, v = ca.SX.sym("g", NG), [ca.SX.sym(f"v{k}", nv) for k in range(N + 1)]
    cons, lb, ub = [], [], []
    f = sum(add_rows(k, ca.vertcat(*v[k - WINDOW:k + 1], g), cons, lb, ub) for k in range(WINDOW, N + 1))
    return {"x": ca.vertcat(g, *v), "f": f, "g": ca.vertcat(*cons)}, lb, ub


def stage_wise():
    nx = WINDOW * nv + NG
    X = ca.SX.sym("X0", nx)
    w, cons, lb, ub, f = [X], [], [], [], 0
    for k in range(WINDOW, N + 1):
        U, X_next = ca.SX.sym(f"U{k}", nv), ca.SX.sym(f"X{k + 1}", nx)
        w += [U, X_next]
        cons.append(X_next - ca.vertcat(X[nv:WINDOW * nv], U, X[WINDOW * nv:]))  # the shift
        lb += [0.0] * nx
        ub += [0.0] * nx
        f += add_rows(k, ca.vertcat(X[:WINDOW * nv], U, X[WINDOW * nv:]), cons, lb, ub)
        X = X_next
    return {"x": ca.vertcat(*w), "f": f, "g": ca.vertcat(*cons)}, lb, ub


def run(label, nlp, lb, ub, solver, opts):
    """One solve after a first one (which sets the solver up), timed in this process' CPU time
    (a shared machine's load changes the wall time by up to 9 times between equal runs)."""
    S = ca.nlpsol("s", solver, nlp, opts)
    S(x0=0.01, lbg=lb, ubg=ub, lbx=-10, ubx=10)
    cpu, wall = time.process_time(), time.perf_counter()
    r = S(x0=0.01, lbg=lb, ubg=ub, lbx=-10, ubx=10)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    st = S.stats()
    its = max(st.get("iter_count", 0), 1)
    own = cpu - sum(v for k, v in st.items() if k.startswith("t_proc_nlp_"))
    print(f"{label}: {nlp['x'].numel()} variables, {len(lb)} rows, {its} iterations, {wall:.2f} s wall; CPU per "
          f"iteration {1000 * cpu / its:.1f} ms, {1000 * own / its:.1f} ms outside the function evaluations; "
          f"f = {float(r['f']):.10g}", flush=True)


print(f"{N} nodes of {nv} variables, {args.neq} equality and {args.nin} inequality rows each "
      f"({args.density:.0%} dense), {NG} globals; lifted: state {WINDOW * nv + NG}, control {nv}")
node, stage = node_wise(), stage_wise()
ipopt = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8, "ipopt.mumps_pivot_order": 0}
fatrop = {"print_time": False, "structure_detection": "auto", "equality": [a == b for a, b in zip(stage[1], stage[2])],
          "fatrop": {"print_level": 0, "tol": 1e-8}}
for _ in range(args.repeats):  # alternated, so that both see the same load
    run("IPOPT (MUMPS), node-wise", *node, "ipopt", ipopt)
    run("fatrop, stage-wise", *stage, "fatrop", fatrop)
