"""Shared fixtures: the bundled hands (the full hand also on its mount) and the Allegro hand, loaded once per session, and the
tip pinch solved for feasibility once per session."""

import numpy as np
import pytest

from hand_models import load_hand
from hand_models.loading import example_robot_data_dir

MODEL_NAMES = ["two_finger", "full_hand", "full_hand_mounted", "allegro"]


@pytest.fixture(scope="session")
def models():
    cache = {}

    def get(name):
        if name not in cache:
            if name == "allegro" and example_robot_data_dir() is None:
                pytest.skip("example-robot-data is not installed")
            # "full_hand_mounted": its free wrist held by six one-DoF joints, as the OCP loads it
            cache[name] = load_hand("full_hand", mounted=True) if name == "full_hand_mounted" else load_hand(name)
        return cache[name]

    return get


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def tip_pinch_j0(solved_j0):
    """The hard tip pinch's problem and its J0 (feasibility) solution from the default guess,
    shared by the OCP, scenario and viewer tests (tests must not modify them)."""
    return solved_j0("tip_pinch_hard")


@pytest.fixture(scope="session")
def solved_j0():
    """J0 (feasibility) of a bundled scenario from its default guess, solved once per session
    (tests must not modify it): ``solved_j0("tip_pinch_soft")``."""
    from dmocc.ocp.problem import GraspProblem
    from dmocc.scenario import load

    cache = {}

    def get(name):
        if name not in cache:
            problem = GraspProblem(load(name))
            cache[name] = (problem, problem.solve("J0"))
        return cache[name]

    return get
