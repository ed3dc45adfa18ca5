"""Verify a director-coordinate hand model against Pinocchio.

``check_hand(model, n_samples, seed)`` draws configurations within the joint
limits and measures, for each, the worst error of

* the nodal reparameterisation: ``Fd(du, q(theta))`` against ``q(theta + du)``;
* the constraints ``g(q(theta))`` and the null-space property ``G P``;
* ``P^T Bt - I`` (the actuation matrix inverts the virtual-work map);
* kinetic energy ``1/2 (P nu)^T M (P nu)`` against Pinocchio's ``1/2 v^T M(theta) v``
  (CRBA) and the gravity potential against ``pin.computePotentialEnergy``.

It returns a plain dictionary (JSON-ready) that the CLI prints and writes.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hand_models.model import HandModel

TOLERANCES = {"Fd": 1e-12, "g": 1e-12, "GP": 1e-12, "PtBt": 1e-12, "kinetic_energy_rel": 1e-10,
              "potential_energy_abs": 1e-12}


def check_hand(model: HandModel, n_samples: int = 20, seed: int = 0, du_scale: float = 0.1) -> dict:
    """Worst errors of the director model against Pinocchio over random configurations."""
    rng = np.random.default_rng(seed)
    data = model.pin_model.createData()
    worst = {key: 0.0 for key in TOLERANCES}
    rank_ok = True
    for _ in range(n_samples):
        theta = model.random_theta(rng)
        q = model.director_q(theta)
        du = du_scale * rng.standard_normal(model.nu)
        q_next = np.asarray(model.Fd(du, q)).ravel()
        worst["Fd"] = max(worst["Fd"], float(np.max(np.abs(q_next - model.director_q(model.integrate(theta, du))))))
        worst["g"] = max(worst["g"], float(np.max(np.abs(np.asarray(model.g(q))))))
        p = np.asarray(model.P(q))
        worst["GP"] = max(worst["GP"], float(np.max(np.abs(np.asarray(model.G(q)) @ p))))
        worst["PtBt"] = max(worst["PtBt"], float(np.max(np.abs(p.T @ np.asarray(model.Bt(q)) - np.eye(model.nu)))))
        rank_ok &= np.linalg.matrix_rank(p) == model.nu
        v = rng.standard_normal(model.nu)
        qdot = p @ model.velocity_from_pinocchio(theta, v)
        ke = 0.5 * qdot @ model.M @ qdot
        ke_pin = 0.5 * v @ pin.crba(model.pin_model, data, theta) @ v
        worst["kinetic_energy_rel"] = max(worst["kinetic_energy_rel"], abs(ke - ke_pin) / abs(ke_pin))
        pe_pin = pin.computePotentialEnergy(model.pin_model, data, theta)
        worst["potential_energy_abs"] = max(worst["potential_energy_abs"], abs(float(model.V(q)) - pe_pin))
    passed = rank_ok and all(worst[k] <= tol for k, tol in TOLERANCES.items())
    return {
        "model": model.name,
        "source": model.source,
        "bodies": model.nb,
        "nq": model.nq,
        "constraints": model.m,
        "dof": model.nu,
        "samples": n_samples,
        "seed": seed,
        "P_full_rank": bool(rank_ok),
        "worst": worst,
        "tolerances": TOLERANCES,
        "passed": bool(passed),
    }
