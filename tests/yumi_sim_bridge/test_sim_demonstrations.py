"""Demonstration planner and data set (yumi_sim_bridge.demonstrations)."""
from __future__ import annotations

import numpy as np
import pytest

from latent_policy_common import contracts
from latent_policy_common.dataset import load_dataset
from yumi_sim_bridge import demonstrations, kinematics, reward


@pytest.fixture(scope='module')
def dataset():
    return demonstrations.build_dataset(size=400, seed=3)


def test_demonstrations_reach_their_goals_without_touching_the_table(dataset):
    ds = dataset
    assert ds.trajectories.shape == (400, 7, 79) and ds.trajectories.dtype == np.float32
    planner = demonstrations.DemonstrationPlanner()
    res = kinematics.execute_kinematic(planner.kin, ds.trajectories)  # replay what is stored
    np.testing.assert_array_equal(res.end_states, ds.end_states)
    e_p, e_yaw = reward.errors(res.end_states, ds.goals)
    assert e_p.max() <= 2e-3 and np.abs(e_yaw).max() <= 0.01
    assert not res.item_status.any()
    paths = kinematics.joint_paths(ds.trajectories)
    assert planner.kin.tcp_height(paths).min() >= contracts.TABLE_TOP_Z
    assert np.all(np.abs(ds.trajectories) <= contracts.JOINT_VELOCITY_LIMIT[None, :, None])


def test_home_pose_and_demonstrations_stay_clear_of_the_joint_limits(dataset):
    lo, hi = contracts.JOINT_LOWER, contracts.JOINT_UPPER
    home = contracts.HOME_POSE
    assert np.minimum(home - lo, hi - home).min() >= 0.3
    paths = kinematics.joint_paths(dataset.trajectories)
    assert np.minimum(paths - lo, hi - paths).min() >= 0.2
    # small velocity noise on the demonstrations never reaches a limit (the old home pose had
    # yumi_joint_5_r on its lower limit: most of these were clipped)
    rng = np.random.default_rng(0)
    noisy = dataset.trajectories + rng.normal(0.0, 0.02, dataset.trajectories.shape).astype(
        np.float32)
    res = kinematics.execute_kinematic(demonstrations.DemonstrationPlanner().kin, noisy)
    assert not np.any(res.item_status & kinematics.STATUS_JOINT_LIMIT)


def test_durations_vary_and_padding_is_zero(dataset):
    ds = dataset
    steps = ds.active_steps
    assert steps.max() <= contracts.NUM_STEPS and steps.min() >= 1
    assert steps.max() - steps.min() >= 10
    t = np.arange(contracts.NUM_STEPS)
    pad = t[None, :] >= steps[:, None]
    assert np.all(ds.trajectories.transpose(0, 2, 1)[pad] == 0.0)
    assert np.all(np.any(ds.trajectories[np.arange(len(ds)), :, steps - 1] != 0, axis=1))


def test_goals_are_uniform_on_the_patch(dataset):
    g = dataset.goals
    assert np.all(g >= contracts.TASK_LOW) and np.all(g <= contracts.TASK_HIGH)
    frac = (g - contracts.TASK_LOW) / (contracts.TASK_HIGH - contracts.TASK_LOW)
    assert np.all(np.abs(frac.mean(axis=0) - 0.5) < 0.06)


def test_same_seed_same_data_set():
    a = demonstrations.build_dataset(size=50, seed=9)
    b = demonstrations.build_dataset(size=50, seed=9)
    c = demonstrations.build_dataset(size=50, seed=10)
    assert a.sha256 == b.sha256
    np.testing.assert_array_equal(a.goals, b.goals)
    assert a.sha256 != c.sha256
    # a prefix of a larger data set is the smaller data set (one goal stream per seed)
    d = demonstrations.build_dataset(size=80, seed=9)
    np.testing.assert_array_equal(d.trajectories[:50], a.trajectories)


def test_cli_writes_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / 'ds'
    args = ['--output', str(out), '--size', '20', '--seed', '1', '--no-progress']
    assert demonstrations.main(args) == 0
    ds = load_dataset(out)
    assert len(ds) == 20 and ds.metadata['seed'] == 1
    assert 'versions' in ds.metadata and ds.metadata['planner']['ik_waypoints'] > 0
    with pytest.raises(SystemExit):
        demonstrations.main(args)
    assert 'already exists' in capsys.readouterr().err
    assert demonstrations.main(args + ['--overwrite']) == 0


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError):
        demonstrations.sample_goals(0, 1)
    with pytest.raises(ValueError):
        demonstrations.sample_goals(5, -1)
    with pytest.raises(ValueError):
        demonstrations.DemonstrationPlanner().plan(np.zeros((3, 2)))
