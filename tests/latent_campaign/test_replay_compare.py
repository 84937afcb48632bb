"""Learning-curve replay verdicts: ok, incomplete (iterations lost with a killed recorder's last
split) and mismatch (a recorded iteration that disagrees with the online curve)."""
from __future__ import annotations

from latent_campaign.replay import compare_curve

ONLINE = {'mean_rewards': [0.25, 0.5], 'episodes': [2, 4]}


def test_complete_and_equal_is_ok():
    iters = {0: {0: 0.2, 1: 0.3}, 1: {0: 0.5, 1: 0.5}}
    assert compare_curve(iters, ONLINE)['status'] == 'ok'


def test_missing_or_partial_iterations_are_incomplete_not_mismatch():
    assert compare_curve({0: {0: 0.2, 1: 0.3}}, ONLINE)['status'] == 'incomplete'
    partial = compare_curve({0: {0: 0.2, 1: 0.3}, 1: {0: 0.9}}, ONLINE)
    assert partial['status'] == 'incomplete' and '[1]' in partial['reason']


def test_a_recorded_iteration_that_differs_is_a_mismatch():
    iters = {0: {0: 0.2, 1: 0.31}, 1: {0: 0.5, 1: 0.5}}
    assert compare_curve(iters, ONLINE)['status'] == 'mismatch'
    assert compare_curve({0: {0: 0.2, 1: 0.31}}, ONLINE)['status'] == 'mismatch'
