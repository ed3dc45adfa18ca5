"""Postural synergies (thesis chapter 6).

    santello_matrix, santello_mean_posture -- SynGrasp's Santello S (20 x 15) and qm
    SynergyMap                -- u = B_w w + B_z z on the full hand (eq. 6.2)
    ClosureProblem, GRASPS    -- grasp closure with synergy, independent or hybrid kinematics
                                 (eq. 6.1-6.9), objectives J1 (6.4) and J2 (6.5)
    run_sweep                 -- tables 6.1-6.3 and the posture pictures for one grasp
"""

from synergies.closure import GRASPS, ClosureProblem, ClosureResult
from synergies.santello import SynergyMap, santello_matrix, santello_mean_posture
from synergies.sweep import run_sweep

__all__ = ["santello_matrix", "santello_mean_posture", "SynergyMap", "ClosureProblem", "ClosureResult", "GRASPS",
           "run_sweep"]
