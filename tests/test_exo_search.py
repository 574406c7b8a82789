"""The free-final-time pieces of the assisted-gait DC (fast, no solve): the time-stretched warm start
against analytic trajectories, and the stride-time search on known functions of the stride time."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from gaitioc.exo.assist import rescaled, stride_search
from gaitioc.ocp.problem import Guess


def test_rescaled_guess_is_the_same_gait_at_the_same_speed():
    T, T2, v = 0.55, 0.5, 0.6
    t = np.linspace(0, T, 41)
    w = 2 * np.pi / (2 * T)
    q = np.stack([v * t, 0.3 * np.sin(w * t)], axis=1)
    qd = np.stack([np.full_like(t, v), 0.3 * w * np.cos(w * t)], axis=1)
    qdd = np.stack([np.zeros_like(t), -0.3 * w ** 2 * np.sin(w * t)], axis=1)
    a = np.full((len(t), 1), 0.2)
    g = rescaled(Guess(t, q, qd, qdd, a, a, np.zeros((len(t), 0))), T2, i_tx=0)
    t2, w2 = g.time, 2 * np.pi / (2 * T2)
    assert t2[-1] == pytest.approx(T2)
    np.testing.assert_allclose(g.q[:, 0], v * t2, atol=1e-12)  # same speed: the distance shrinks with the time
    np.testing.assert_allclose(g.qdot[:, 0], v, atol=1e-12)
    np.testing.assert_allclose(g.q[:, 1], 0.3 * np.sin(w2 * t2), atol=1e-12)  # same shape per % of the cycle
    np.testing.assert_allclose(g.qdot[:, 1], 0.3 * w2 * np.cos(w2 * t2), atol=1e-12)
    np.testing.assert_allclose(g.qddot[:, 1], -0.3 * w2 ** 2 * np.sin(w2 * t2), atol=1e-12)
    np.testing.assert_allclose(g.activation, a)


@dataclass
class _Sol:
    duration: float
    objective: float
    success: bool = True


def _search(J, T0, bounds=(0.6, 2.0), fail=lambda T: False):
    calls = []

    def solve_at(T, start):
        calls.append((T, 2 * start.duration))
        return _Sol(T / 2, J(T), not fail(T))

    best = stride_search(solve_at, _Sol(T0 / 2, J(T0)), bounds)
    return 2 * best.duration, calls


@pytest.mark.parametrize("T0", [0.8, 1.07, 1.5])
def test_stride_search_finds_the_minimum(T0):
    T, calls = _search(lambda T: (T - 1.07) ** 2 + 0.3 * (T - 1.07) ** 4 + 0.02, T0)
    assert T == pytest.approx(1.07, abs=5e-3)
    assert len(calls) < 25
    solved = [T0]
    for Tk, T_start in calls:  # each solve starts from the nearest stride time already solved
        assert abs(T_start - Tk) == pytest.approx(min(abs(s - Tk) for s in solved))
        solved.append(Tk)


def test_stride_search_stops_at_a_bound():
    T, _ = _search(lambda T: -T, 1.0, bounds=(0.6, 1.3))
    assert T == pytest.approx(1.3)


def test_stride_search_skips_failed_solves():
    T, calls = _search(lambda T: (T - 1.2) ** 2, 1.0, fail=lambda T: T > 1.25)
    assert 1.15 < T <= 1.25
    assert any(Tk > 1.25 for Tk, _ in calls)
    assert all(start <= 1.25 for _, start in calls)  # never from a failed solve
