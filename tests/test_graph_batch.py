"""Our Levenberg-Marquardt over graph.linearize: monotone, and the same minimum as gtsam's optimiser."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest
from test_graph_tools import open_sky  # noqa: F401  (session fixture)

from dr_fg.graph.batch import levenberg_marquardt
from dr_fg.graph.config import BatchConfig, JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.online import OnlineSmoother

TIGHT = BatchConfig(relative_tolerance=1e-15, absolute_tolerance=0.0, max_iterations=100)


@pytest.fixture(scope="module")
def small_problem(open_sky):  # noqa: F811
    """The joint graph of the first 12 s (about 240 nodes), started from perturbed online states."""
    inputs = JointInputs.from_drive(open_sky.drive, open_sky.gnss, p0_enu_m=np.zeros(3), camera=False)
    keep = inputs.can_t_s <= inputs.can_t_s[0] + 12.0
    short = dataclasses.replace(
        inputs,
        can_t_s=inputs.can_t_s[keep],
        wheel_speed_mps=inputs.wheel_speed_mps[keep],
        yaw_rate_radps=inputs.yaw_rate_radps[keep],
    )
    res = OnlineSmoother(short, JointConfig()).run()
    rng = np.random.default_rng(11)
    delta = gtsam.VectorValues()
    dims = res.values.dims()
    for key in res.values.keys():
        delta.insert(key, rng.normal(0.0, 0.01, dims[key]))
    return res.graph, res.values.retract(delta)


def test_cost_decreases_monotonically(small_problem):
    graph, initial = small_problem
    lm = levenberg_marquardt(graph, initial, TIGHT)
    assert lm.n_iterations >= 2
    assert np.all(np.diff(lm.cost) < 0.0)
    assert lm.cost[-1] == pytest.approx(graph.error(lm.values))
    assert lm.cost[-1] < 0.5 * lm.cost[0]


def test_matches_gtsam_levenberg_marquardt(small_problem):
    graph, initial = small_problem
    ours = levenberg_marquardt(graph, initial, TIGHT).values
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-15)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(100)
    theirs = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    diff = theirs.localCoordinates(ours)
    worst = max(float(np.abs(diff.at(k)).max()) for k in ours.keys())
    assert worst < 1e-6
    assert graph.error(ours) == pytest.approx(graph.error(theirs), rel=1e-9)


def test_stops_when_no_step_helps(small_problem):
    """Started at its own minimum, no damped step lowers the cost: the loop ends without moving."""
    graph, initial = small_problem
    minimum = levenberg_marquardt(graph, initial, TIGHT).values
    again = levenberg_marquardt(graph, minimum, BatchConfig(lambda_max=1e-3))
    assert again.n_iterations <= 1
    assert again.cost[-1] <= again.cost[0]
