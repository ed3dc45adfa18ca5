"""Shared fixtures: the bundled hands and the Allegro hand, loaded once per session, and the
tip pinch solved for feasibility once per session."""

import numpy as np
import pytest

from hand_models import load_hand
from hand_models.loading import example_robot_data_dir

MODEL_NAMES = ["two_finger", "full_hand", "allegro"]


@pytest.fixture(scope="session")
def models():
    cache = {}

    def get(name):
        if name not in cache:
            if name == "allegro" and example_robot_data_dir() is None:
                pytest.skip("example-robot-data is not installed")
            cache[name] = load_hand(name)
        return cache[name]

    return get


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def tip_pinch_j0():
    """The hard tip pinch's problem and its J0 (feasibility) solution from the default guess,
    shared by the OCP, scenario and viewer tests (tests must not modify them)."""
    from dmocc.scenario import load

    problem = load("tip_pinch_hard").problem()
    return problem, problem.solve("J0")
