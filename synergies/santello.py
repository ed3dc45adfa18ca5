"""The Santello synergy matrix mapped onto the full hand (thesis 6.1, eq. 6.2).

``S`` (20 x 15) and the mean posture ``qm`` are SynGrasp's (package data, see
``synergies/data/README.md``). Row ``i`` of S is joint ``ROW_JOINTS[i]`` of
``full_hand`` (the mapping of the README's table). The thumb MCP abduction, the second
axis of the nino MCP, is not driven by S: in the synergy model it stays at its
current value. The free wrist (six DoF) stays independent of S.

``SynergyMap(model, n_z)`` gives the increment ``u = B_w w + B_z z`` of the full hand's
minimal coordinates (``u`` in the model's order, eq. 6.2 for the finger rows) from wrist
increments ``w`` (6) and synergy amplitudes ``z`` (the first ``n_z`` columns).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

DATA = Path(__file__).parent / "data"
ROW_JOINTS = (
    "thumb_cmc_abduction", "thumb_cmc_flexion", "thumb_mcp_flexion", "thumb_ip",
    "index_mcp_abduction", "index_mcp_flexion", "index_pip", "index_dip",
    "middle_mcp_abduction", "middle_mcp_flexion", "middle_pip", "middle_dip",
    "ring_mcp_abduction", "ring_mcp_flexion", "ring_pip", "ring_dip",
    "little_mcp_abduction", "little_mcp_flexion", "little_pip", "little_dip",
)
UNDRIVEN = ("thumb_mcp_abduction",)


def santello_matrix() -> np.ndarray:
    """S (20 x 15), parsed from the package's copy of SynGrasp's data (full precision)."""
    with open(DATA / "santello_synergies_S.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return np.array([[float(r[f"syn{k}"]) for k in range(1, 16)] for r in rows])


def santello_mean_posture() -> np.ndarray:
    """qm (20, rad) in SynGrasp's joint conventions."""
    with open(DATA / "santello_mean_posture_qm.csv", newline="") as f:
        return np.array([float(r["qm_rad"]) for r in csv.DictReader(f)])


class SynergyMap:
    """Linear map ``u = B_w w + B_z z`` from wrist increments and synergy amplitudes to the
    increments of the model's minimal coordinates (eq. 6.2)."""

    def __init__(self, model, n_z: int = 15):
        if not 1 <= n_z <= 15:
            raise ValueError(f"n_z must be between 1 and 15, got {n_z}")
        names = [name for j in model.moving_joints for name in j.urdf_joints]
        dof = {}
        for j in model.moving_joints:
            for k, name in enumerate(j.urdf_joints):
                dof[name] = j.dofs.start + k
        missing = [n for n in ROW_JOINTS if n not in dof]
        if missing:
            raise ValueError(f"{model.name} has no joints {missing} for the Santello rows")
        if not model.floating_base:
            raise ValueError(f"{model.name}: the synergy model needs a free wrist (floating base)")
        self.model, self.n_z = model, n_z
        self.joint_names = names
        S = santello_matrix()[:, :n_z]
        self.B_w = np.zeros((model.nu, 6))
        self.B_w[:6, :6] = np.eye(6)
        self.B_z = np.zeros((model.nu, n_z))
        for row, name in enumerate(ROW_JOINTS):
            self.B_z[dof[name]] = S[row]
        root = set(model.moving_joints[0].urdf_joints) | {model.moving_joints[0].name}  # the free wrist (or its mount)
        self.finger_dofs = np.array(sorted(dof[n] for n in names if n not in root))

    def __call__(self, w, z):
        """``u`` (nu) for wrist increments ``w`` (6) and amplitudes ``z`` (n_z); NumPy or CasADi."""
        return self.B_w @ w + self.B_z @ z
