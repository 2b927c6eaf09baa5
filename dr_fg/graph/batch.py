"""Offline batch: our own Levenberg-Marquardt over ``graph.linearize`` on a Python-owned Values.

gtsam's own optimisers hand every ``CustomFactor`` a copy of the whole Values on each call, which makes a
drive-long graph quadratic in its length. Here the nonlinear graph is linearised and evaluated from
Python (each factor then receives a reference), and each step is solved by gtsam's sparse multifrontal
elimination with a fill-reducing ordering computed once (the structure never changes). The cost per
iteration is therefore linear in the drive's length.

The iteration follows gtsam's ``LevenbergMarquardtOptimizer`` with its defaults: damping ``lambda I``
added as one unit prior per variable, a step is accepted when it lowers the cost, lambda is divided by
``lambda_factor`` after an accepted step and multiplied by it after a rejected one (or when the damped
system is indeterminate for the elimination). The cost is ``graph.error`` (half the squared
whitened error, robust losses included), so accepted steps decrease it monotonically. It stops when an
accepted step lowers the cost by less than ``relative_tolerance`` (relatively) or
``absolute_tolerance``, when no step is accepted below ``lambda_max``, or after ``max_iterations``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gtsam
import numpy as np

from dr_fg.errors import EstimationError
from dr_fg.graph.config import BatchConfig


@dataclass(frozen=True)
class LmResult:
    """Outcome of :func:`levenberg_marquardt`.

    Attributes
    ----------
    values : the optimised states.
    cost : cost after each accepted iteration, the initial cost first (``graph.error``, unitless).
    lambdas : damping of each accepted step.
    n_iterations : accepted steps. n_rejected : rejected trial steps.
    stop : why it stopped: ``"relative"``, ``"absolute"``, ``"lambda"`` or ``"iterations"``.
    linearize_s, solve_s, error_s : wall time spent linearising, eliminating and evaluating the cost.
    """

    values: gtsam.Values
    cost: list[float]
    lambdas: list[float]
    n_iterations: int
    n_rejected: int
    stop: str
    linearize_s: float
    solve_s: float
    error_s: float


def _damping(values: gtsam.Values) -> list[tuple[int, np.ndarray]]:
    """(key, identity of the key's tangent dimension) for every variable."""
    dims = values.dims()
    eyes: dict[int, np.ndarray] = {}
    return [(int(k), eyes.setdefault(d, np.eye(d))) for k, d in ((k, dims[k]) for k in values.keys())]


def _ordering(lin: gtsam.GaussianFactorGraph, kind: str) -> gtsam.Ordering:
    if kind == "metis":
        return gtsam.Ordering.MetisGaussianFactorGraph(lin)
    return gtsam.Ordering.ColamdGaussianFactorGraph(lin)


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, config: BatchConfig | None = None
) -> LmResult:
    """Minimise ``graph.error`` from ``initial`` (see module text).

    Parameters
    ----------
    graph : the nonlinear factor graph (custom factors included).
    initial : starting values for every key of ``graph``.
    config : iteration limits, tolerances, damping and ordering.

    Raises
    ------
    EstimationError
        When the initial cost is not finite.
    """
    cfg = config or BatchConfig()
    values = gtsam.Values(initial)
    t_err = time.perf_counter()
    cost = graph.error(values)
    error_s = time.perf_counter() - t_err
    if not math.isfinite(cost):
        raise EstimationError(f"the initial cost of the batch is not finite ({cost})")
    damping = _damping(values)
    costs, lambdas = [cost], []
    lam = cfg.lambda_initial
    ordering = None
    lin_s = solve_s = 0.0
    n_rejected = 0
    stop = "iterations"
    for _ in range(cfg.max_iterations):
        t0 = time.perf_counter()
        lin = graph.linearize(values)
        lin_s += time.perf_counter() - t0
        if ordering is None:
            ordering = _ordering(lin, cfg.ordering)
        accepted = False
        while lam <= cfg.lambda_max:
            t0 = time.perf_counter()
            damped = gtsam.GaussianFactorGraph()
            damped.push_back(lin)
            root = math.sqrt(lam)
            zero = {}
            for key, eye in damping:
                d = eye.shape[0]
                damped.add(key, root * eye, zero.setdefault(d, np.zeros(d)))
            try:
                delta = damped.optimize(ordering)
            except RuntimeError:  # indeterminate at this damping: damp more, as gtsam's LM does
                delta = None
            solve_s += time.perf_counter() - t0
            if delta is not None:
                t0 = time.perf_counter()
                trial = values.retract(delta)
                new_cost = graph.error(trial)
                error_s += time.perf_counter() - t0
                if math.isfinite(new_cost) and new_cost < cost:
                    accepted = True
                    break
            n_rejected += 1
            lam *= cfg.lambda_factor
        if not accepted:
            stop = "lambda"
            break
        decrease = cost - new_cost
        values, cost = trial, new_cost
        costs.append(cost)
        lambdas.append(lam)
        lam = max(lam / cfg.lambda_factor, 1e-300)
        if decrease <= cfg.absolute_tolerance:
            stop = "absolute"
            break
        if decrease <= cfg.relative_tolerance * costs[-2]:
            stop = "relative"
            break
    return LmResult(
        values=values,
        cost=costs,
        lambdas=lambdas,
        n_iterations=len(lambdas),
        n_rejected=n_rejected,
        stop=stop,
        linearize_s=lin_s,
        solve_s=solve_s,
        error_s=error_s,
    )
