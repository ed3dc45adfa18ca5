"""The largest lift of a scenario's object with its contacts held (the held contact and
alignment rows of the manipulation nodes, the joint limits, the digits' clearance), from the
closure posture: a static, kinematic bound on the task's lift, for choosing study ranges
(issue 26; dmocc/studies/robustness_allegro.toml).

    python docs/experiments/lift_reach.py allegro_pinch allegro_tripod
"""

import sys
import numpy as np, casadi as ca
from dmocc.ocp.problem import GraspProblem
from dmocc.scenario import load
for name in sys.argv[1:]:
    p = GraspProblem(load(name)); g = p.geometry; c = p.closure
    theta, xi = ca.SX.sym("theta", g.model.nu), ca.SX.sym("xi", 6)
    q0 = p.q_obj_start
    R0 = np.column_stack([q0[3:6], q0[6:9], q0[9:12]])
    K = ca.skew(xi[3:]); a2 = ca.dot(xi[3:], xi[3:]) + 1e-16; a = ca.sqrt(a2)
    R = ca.DM(R0) @ (ca.DM.eye(3) + ca.sin(a) / a * K + (1 - ca.cos(a)) / a2 * K @ K)
    qo = ca.vertcat(ca.DM(q0[:3]) + xi[:3], R[:, 0], R[:, 1], R[:, 2])
    q = g.model.Phi(theta); rho, rho_o = ca.DM(c["rho"]), ca.DM(c["rho_obj"])
    kc, ka = g.independent_held_rows(c, q0)
    rows = ca.vertcat(g.contact_rows(q, qo, rho, rho_o, ca.DM(g.nc, 0), held=True, object_frame=True)[kc],
                      g.alignment_rows(q, qo, rho, rho_o)[ka])
    clear, lower = g.clearance_rows(q, qo)
    lo, hi = p.lower, p.upper
    x = ca.vertcat(theta, xi)
    nlp = {"x": x, "f": -xi[2], "g": ca.vertcat(rows, clear)}
    S = ca.nlpsol("s", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": 0})
    r = S(x0=np.concatenate([c["theta"], np.zeros(6)]), lbx=np.concatenate([lo, -np.inf * np.ones(6)]),
          ubx=np.concatenate([hi, np.inf * np.ones(6)]), lbg=np.concatenate([np.zeros(rows.shape[0]), lower]),
          ubg=np.concatenate([np.zeros(rows.shape[0]), np.inf * np.ones(len(lower))]))
    print(name, S.stats()["return_status"], "largest lift with the contacts held %.1f mm" % (1e3 * float(r["x"][-6 + 2])))
