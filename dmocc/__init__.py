"""Discrete mechanics and optimal control for constrained systems (DMOCC) of grasping.

Command line
    dmocc (``dmocc.cli.main``) -- ``dmocc --help`` lists the commands
Checks
    check_hand -- verify a director model against Pinocchio (kinematics, energies, constraints)
"""

from dmocc.checks import check_hand

__all__ = ["check_hand"]
