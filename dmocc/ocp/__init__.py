"""The hybrid grasping optimal control problem (thesis 4.4), assembled from parts.

- :mod:`dmocc.ocp.problem`: :class:`~dmocc.ocp.problem.GraspProblem`, a scenario's problem,
  built once (``solve``, ``update``, ``pack``);
- :mod:`dmocc.ocp.geometry`: where the contacts lie on the digits and the object, and the
  contact, alignment and clearance rows that follow;
- :mod:`dmocc.ocp.closure`: the kinematic closure posture and the constraints of the closure event;
- :mod:`dmocc.ocp.node_terms`: the per-node CasADi functions (DEL rows, contact rows, cones, gaps);
- :mod:`dmocc.ocp.transcription`: the NLP, phase by phase;
- :mod:`dmocc.ocp.joint_variables`: independent or synergy-driven joint angles and torques;
- :mod:`dmocc.ocp.task_terms`, :mod:`dmocc.ocp.objectives`: the task's terms and the registry
  of objectives (J0-J4 and a user's);
- :mod:`dmocc.ocp.initial_guess`, :mod:`dmocc.ocp.solve_strategy`,
  :mod:`dmocc.ocp.closure_quality`: the start, IPOPT's settings and attempts, grasp quality
  at closure.

Nothing is imported here, so that the lower layers (``dmocc.schema`` takes the objectives'
names from the registry) can import a part without the problem.
"""
