"""Discrete mechanics and optimal control for constrained systems (DMOCC) of grasping.

Discrete mechanics (thesis 4.3)
    hand_mechanics, object_mechanics -- discrete Lagrangian, DEL residuals, Legendre transforms
    Contact, make_contact, contact_constraints -- PwoF, hard and soft contacts (eq. 3.11-3.19)
    simulate, Trajectory, StepConvergenceError -- forward dynamics by the DEL equations
    HeldObject, PreviousNode       -- simulate's held object and two-node start
Optimal control (thesis 4.4-5)
    MathematicalProgram            -- variables, grouped constraints, costs, solve -> result
    GraspProblem, GraspSolution    -- the hybrid grasping OCP and its saved solution
    objectives.register            -- J0-J4 and user objectives, one registry
    refine.refine                  -- the same grasp at N, 2N, 4N nodes per phase
    scenarios.load, run_study      -- bundled scenarios; J0..J4 studies with tables (figures: plots.study_figures)
Seeing results
    view, export_html              -- meshcat viewer on loopback; self-contained HTML animation
Checks and benchmarks
    check_hand -- verify a director model against Pinocchio
    bench      -- ``dmocc bench ...`` figures
Command line
    dmocc (``dmocc.cli.main``) -- ``dmocc --help`` lists the commands
"""

from dmocc.checks import check_hand
from dmocc.contacts import Contact, contact_constraints, make_contact
from dmocc.lagrangian import hand_mechanics, object_mechanics
from dmocc.simulate import HeldObject, PreviousNode, StepConvergenceError, Trajectory, simulate
from dmocc.program import MathematicalProgram
from dmocc import scenario as scenarios
from dmocc.ocp import objectives
from dmocc.ocp.problem import GraspProblem
from dmocc.solution import GraspSolution
from dmocc.study import run_study
from dmocc.viewer import export_html, view

__all__ = [
    "hand_mechanics", "object_mechanics", "Contact", "make_contact", "contact_constraints",
    "simulate", "Trajectory", "StepConvergenceError", "HeldObject", "PreviousNode", "check_hand",
    "MathematicalProgram", "GraspProblem", "GraspSolution", "objectives", "scenarios", "run_study", "view",
    "export_html",
]
