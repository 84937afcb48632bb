"""Reward and success predicate of the picking task (yumi_sim_bridge.reward)."""
from __future__ import annotations

import numpy as np
import pytest

from latent_policy_common import contracts
from yumi_sim_bridge import reward


def _goals(n=50, seed=0):
    return np.random.default_rng(seed).uniform(contracts.TASK_LOW, contracts.TASK_HIGH, (n, 3))


def test_reward_is_one_at_the_grasp_pose():
    z = _goals()
    r, ok = reward.reward(reward.grasp_pose(z), z)
    np.testing.assert_allclose(r, 1.0)
    assert ok.all()


def test_reward_decreases_with_position_and_yaw_error():
    z = _goals(1)
    base = reward.grasp_pose(z)
    offsets = np.linspace(0.0, 0.3, 31)
    r_pos = [reward.reward(base + [d, 0, 0, 0, 0, 0], z)[0][0] for d in offsets]
    r_z = [reward.reward(base + [0, 0, d, 0, 0, 0], z)[0][0] for d in offsets]
    r_yaw = [reward.reward(base + [0, 0, 0, 0, 0, d * 10], z)[0][0] for d in offsets]
    for seq in (r_pos, r_z, r_yaw):
        assert np.all(np.diff(seq) < 0)
        assert 0.0 < seq[-1] < 1.0
    # Gaussian in position with sigma = POSITION_SCALE
    np.testing.assert_allclose(reward.reward(base + [reward.POSITION_SCALE, 0, 0, 0, 0, 0], z)[0],
                               np.exp(-0.5))
    # usable gradient across the patch: a corner-to-centre error still gives a non-zero reward
    far = reward.reward(base + [0.125, 0.15, 0, 0, 0, 0], z)[0][0]
    assert 1e-4 < far < 0.1


def test_reward_ignores_roll_pitch_and_is_periodic_in_yaw():
    z = _goals(5)
    base = reward.grasp_pose(z)
    r0, _ = reward.reward(base + [0, 0, 0, 0.3, -0.2, 0], z)
    np.testing.assert_allclose(r0, 1.0)
    r1, _ = reward.reward(base + [0, 0, 0, 0, 0, 2 * np.pi], z)
    np.testing.assert_allclose(r1, 1.0)


def test_success_predicate_thresholds():
    z = _goals(1)
    base = reward.grasp_pose(z)
    assert reward.reward(base + [0.0099, 0, 0, 0, 0, 0.099], z)[1][0]
    assert not reward.reward(base + [0.0101, 0, 0, 0, 0, 0], z)[1][0]
    assert not reward.reward(base + [0, 0, 0, 0, 0, 0.101], z)[1][0]


@pytest.mark.parametrize('end,task', [
    (np.zeros((3, 5)), np.zeros((3, 3))), (np.zeros((3, 6)), np.zeros((2, 3))),
    (np.full((1, 6), np.nan), np.zeros((1, 3))), (np.zeros((1, 6)), np.zeros((1, 4)))])
def test_bad_shapes_raise_value_error(end, task):
    with pytest.raises(ValueError):
        reward.reward(end, task)
