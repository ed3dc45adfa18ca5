"""The objectives of the grasping OCP (thesis eq. 4.46-4.50), in one registry.

An objective is a named term of the transcription: a function of the :class:`Terms` the
OCP hands it (its variables and the quantities the objectives share) that returns a scalar
CasADi expression. The OCP weighs every registered objective by a parameter of the program
(``GraspProblem.weights``, in registration order), so a study switches objectives without
building the problem again; the CLI, the schemas, studies and reports take the names from
here. A new objective is one function and its registration, before the problems that use it
are built::

    from dmocc.ocp.objectives import register

    @register("J5", "squared final joint speed (rad^2 s^-2)")
    def final_joint_speed(t):
        h = t.dt(t.N - 1)
        return 0.5 * casadi.sumsqr((t.theta[t.N, :] - t.theta[t.N - 1, :]) / h)

and ``GraspProblem.solve("J5")`` solves for it (the CLI, study files and reports offer the
thesis' five, ``THESIS``). ``per_node`` marks a sum over the
nodes (not an integral over time), which grids of different node counts compare per node
(``dmocc.refine``, and the weights carried from one grid to another).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class Terms:
    """What an objective may use of the transcription (time-first SX matrices)."""

    theta: ca.SX  # (N + 1, nu) joint angles at the nodes
    tau: ca.SX  # (N + 1, nu) joint torques at the nodes (linear in between)
    dt: Callable[[int], ca.SX]  # the duration of interval n, between nodes n and n + 1
    nk: int  # the closure node (N_k)
    N: int  # the last node (N_k + N_m)
    contact_centroid: ca.SX  # (3,) the centroid of the contact points at closure (world)
    object_start: ca.DM  # (12,) the object's director configuration before it moves
    normal_forces: list  # per manipulation node: the contacts' normal forces (N)
    arm: np.ndarray  # bool per joint: a base, arm or wrist joint of the hand description
    forearm: np.ndarray  # bool per joint: the arm that holds the hand (an "arm" or "base" joint: a forearm, a mount)
    lower: np.ndarray  # joint limits (rad)
    upper: np.ndarray


@dataclass(frozen=True)
class Objective:
    name: str
    description: str  # what it measures, its equation and units
    expression: Callable[[Terms], ca.SX]
    per_node: bool = False


_REGISTRY: dict[str, Objective] = {}


def register(name: str, description: str, per_node: bool = False):
    """Decorator: register ``function(terms) -> SX`` as the objective ``name``."""

    def add(function: Callable[[Terms], ca.SX]) -> Callable[[Terms], ca.SX]:
        if name in _REGISTRY:
            raise ValueError(f"objective {name!r} is registered already ({_REGISTRY[name].description})")
        _REGISTRY[name] = Objective(name, description, function, per_node)
        return function

    return add


def unregister(name: str) -> None:
    """Remove a user objective (the thesis' J0-J4 stay)."""
    if name in THESIS:
        raise ValueError(f"{name} is one of the thesis' objectives {THESIS}; it cannot be removed")
    del _REGISTRY[name]


def names() -> tuple[str, ...]:
    """The registered objectives, in the order of the OCP's weight vector."""
    return tuple(_REGISTRY)


def get(name: str) -> Objective:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"objective must be one of {names()}, not {name!r}") from None


def weights(objective, labels: tuple[str, ...] | None = None) -> np.ndarray:
    """The weight vector over ``labels`` (default :func:`names`; a built problem's own
    ``objective_names``) of an objective name or of a weight vector."""
    labels = names() if labels is None else tuple(labels)
    if isinstance(objective, str):
        if objective not in labels:
            raise ValueError(f"objective must be one of {labels} or a weight vector, not {objective!r}")
        w = np.zeros(len(labels))
        w[labels.index(objective)] = 1.0
        return w
    w = np.asarray(objective, float)
    if w.shape != (len(labels),):
        raise ValueError(f"a weighted objective needs {len(labels)} weights ({', '.join(labels)}), got shape {w.shape}")
    return w


@register("J0", "unity (feasibility), eq. 4.46")
def unity(t: Terms) -> ca.SX:
    return ca.SX(1)


@register("J1", "grasp contact polygon centroid, eq. 4.47 (m^2)")
def contact_centroid(t: Terms) -> ca.SX:
    """Half the squared distance of the contacts' centroid at closure from the object's centre."""
    return 0.5 * ca.sumsqr(t.contact_centroid - t.object_start[0:3])


@register("J2", "rate of change of control torques, eq. 4.48 (N^2 m^2 s^-1)")
def torque_rate(t: Terms) -> ca.SX:
    """The integral of |d tau / dt|^2 / 2 of the piecewise linear torques, the forearm's (or the
    mount's, whose forces and torques hold the whole hand) left out."""
    sel = np.where(~t.forearm)[0].tolist()
    j2 = 0
    for n in range(t.N):
        j2 += 0.5 * ca.sumsqr(t.tau[n + 1, sel] - t.tau[n, sel]) / t.dt(n)
    return j2


@register("J3", "normal contact forces, eq. 4.49 (N^2)", per_node=True)
def normal_forces(t: Terms) -> ca.SX:
    """Half the sum of the squared normal forces over the manipulation nodes."""
    return 0.5 * ca.sumsqr(ca.vertcat(*t.normal_forces))


@register("J4", "comfortable joint flexion, eq. 4.50 (-)")
def comfortable_flexion(t: Terms) -> ca.SX:
    """The finger joints at closure off the middle of their ranges, over the ranges."""
    fingers = np.where(~t.arm)[0].tolist()
    mid = (t.upper + t.lower) / 2
    span = t.upper - t.lower
    return 0.5 * ca.sumsqr((t.theta[t.nk, fingers].T - mid[fingers]) / span[fingers])


THESIS = ("J0", "J1", "J2", "J3", "J4")
