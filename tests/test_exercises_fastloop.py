"""The self-checks of notebook 12: right answers pass, slips get their hint, shortcuts fail."""

from __future__ import annotations

import numpy as np

from quadlab.exercises import REFINED_CASE, check_fractional_shift, check_refined_nodes
from quadlab.exercises._feedback import FILL_IN
from quadlab.warmshift import locate


def test_the_refined_grid_has_its_fine_and_coarse_intervals():
    fine, n_fine, coarse, horizon = REFINED_CASE
    right = n_fine + round((horizon - n_fine * fine) / coarse)  # 5 + 19, by hand
    assert check_refined_nodes(right)
    assert check_refined_nodes(float(right))
    assert "nodes" in check_refined_nodes(right + 1).message
    assert not check_refined_nodes(right - 1)
    assert check_refined_nodes(None) == FILL_IN
    # Another grid, where the two slips differ.
    assert "take up part of the horizon" in check_refined_nodes(14, 0.05, 4, 0.1, 1.0).message
    assert check_refined_nodes(12, 0.05, 4, 0.1, 1.0)


def by_hand(times, X, delta):
    # Each state's column interpolated at the shifted times, the last node held past the end.
    return np.column_stack([np.interp(times + delta, times, X[:, i]) for i in range(X.shape[1])])


def test_a_right_fractional_shift_passes():
    assert check_fractional_shift(by_hand)


def test_the_shift_slips_get_their_hints():
    def whole(times, X, delta):
        return np.vstack([X[1:], X[-1:]])

    def not_moved(times, X, delta):
        return X.copy()

    def runs_off(times, X, delta):
        out = by_hand(times, X, delta)
        slope = (X[-1] - X[-2]) / (times[-1] - times[-2])
        out[-1] = X[-1] + delta * slope  # extrapolated past the horizon
        return out

    assert "whole interval" in check_fractional_shift(whole).message
    assert "must move on" in check_fractional_shift(not_moved).message
    assert "last row" in check_fractional_shift(runs_off).message
    assert "returned" in check_fractional_shift(lambda t, X, d: X[:-1]).message
    assert check_fractional_shift(lambda t, X, d: None) == FILL_IN


def test_a_shift_that_calls_the_package_fails():
    def copied(times, X, delta):
        j, w = locate(times, times + delta)
        nxt = np.minimum(j + 1, len(times) - 1)
        return (1 - w)[:, None] * X[j] + w[:, None] * X[nxt]

    assert "quadlab's own" in check_fractional_shift(copied).message
