"""``dmocc bench grasp --baseline REV`` (issue 28): the revision is checked before anything
runs, and the comparison is this code's median solve time over the baseline's, with both
iteration counts, per scenario and objective."""

import pytest

from dmocc import bench
from dmocc.cli import main


def test_a_revision_the_repository_does_not_have_is_refused_at_once(capsys):
    assert main(["bench", "grasp", "--baseline", "no-such-revision"]) == 2
    err = capsys.readouterr().err
    assert "--baseline 'no-such-revision': not a commit of the repository at" in err


def test_the_head_commit_is_a_baseline():
    repo, commit = bench.baseline_commit("HEAD")
    assert (repo / "dmocc" / "bench.py").is_file() and len(commit) == 40


def test_ratios_are_this_codes_median_over_the_baselines():
    current = {"scenarios": {"tip": {"ipopt": {"J0": {"median_s": 3.0, "iterations": 100, "audit": "passes"},
                                              "J2": {"median_s": 1.0, "iterations": 40, "audit": "passes"}}}}}
    baseline = {"scenarios": {"tip": {"ipopt": {"J0": {"median_s": 6.0, "iterations": 228}}}}}
    r = bench.ratios(current, baseline)
    assert r["tip"]["J0"] == {"time_ratio": pytest.approx(0.5), "iterations": 100, "baseline_iterations": 228,
                              "audit": "passes", "baseline_audit": None}
    assert r["tip"]["J2"] == {"time_ratio": None, "iterations": 40, "baseline_iterations": None,
                              "audit": "passes", "baseline_audit": None}
