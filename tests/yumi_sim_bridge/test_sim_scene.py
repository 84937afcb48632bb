"""The pybullet scene: reset/render determinism, independence of simulators, physics mode."""
from __future__ import annotations

import numpy as np
import pybullet
import pytest

from latent_policy_common import contracts
from yumi_sim_bridge import task
from yumi_sim_bridge.demonstrations import DemonstrationPlanner, sample_goals
from yumi_sim_bridge.simulator import YumiSim

# Measured kinematic-vs-physics agreement on demonstrations (README): about 0.3 mm, 1 mrad.
PHYSICS_POSITION_TOLERANCE = 1e-3  # m
PHYSICS_YAW_TOLERANCE = 3e-3  # rad


@pytest.fixture(scope='module')
def sim():
    s = YumiSim()
    yield s
    s.close()


@pytest.fixture(scope='module')
def demos(sim):
    goals = sample_goals(4, 11)
    traj, _, _ = DemonstrationPlanner(sim.kinematics).plan(goals)
    return traj, goals


def test_reset_returns_image_pose_and_task_state(sim):
    image, (pos, quat), z = sim.reset(5)
    assert image.shape == (128, 128, 3) and image.dtype == np.uint8
    np.testing.assert_array_equal(z, task.sample_task_state(5))
    assert np.all(z >= contracts.TASK_LOW) and np.all(z <= contracts.TASK_HIGH)
    np.testing.assert_allclose(pos[:2], z[:2])
    np.testing.assert_allclose(2 * np.arctan2(quat[2], quat[3]), z[2])
    # the red object is visible in the policy image
    red = (image[:, :, 0] > 150) & (image[:, :, 1] < 80) & (image[:, :, 2] < 80)
    assert red.sum() >= 10
    big = sim.render(640, 480)
    assert big.shape == (480, 640, 3)


def test_same_seed_same_image_different_seed_different_image(sim):
    a, _, za = sim.reset(1)
    b, _, zb = sim.reset(2)
    c, _, zc = sim.reset(1)
    np.testing.assert_array_equal(a, c)
    np.testing.assert_array_equal(za, zc)
    assert not np.array_equal(a, b) and not np.array_equal(za, zb)


def test_reset_batch_matches_reset(sim):
    images, states = sim.reset_batch([3, 4, 3])
    np.testing.assert_array_equal(states, task.sample_task_states([3, 4, 3]))
    np.testing.assert_array_equal(images[0], images[2])
    np.testing.assert_array_equal(images[1], sim.reset(4)[0])
    none, states2 = sim.reset_batch([3, 4], render=False)
    assert none is None
    np.testing.assert_array_equal(states2, states[:2])


def test_camera_info(sim):
    info = sim.camera_info(640, 480)
    assert (info['width'], info['height']) == (640, 480)
    k = np.array(info['k']).reshape(3, 3)
    assert k[0, 0] == k[1, 1] > 0 and k[0, 2] == 319.5 and k[1, 2] == 239.5
    assert len(info['p']) == 12 and np.isclose(np.linalg.norm(info['orientation_xyzw']), 1.0)


def test_two_simulators_do_not_interfere(sim, demos):
    traj, goals = demos
    other = YumiSim()
    try:
        img_a, _, _ = sim.reset(21)
        other.reset(22)
        other.execute(traj[:1], goals[:1], mode='physics')
        np.testing.assert_array_equal(sim.render(), img_a)
        np.testing.assert_array_equal(sim.task_state, task.sample_task_state(21))
        np.testing.assert_array_equal(other.render(), other.reset(22)[0])
        alone = sim.execute(traj[:1], goals[:1], mode='physics').end_states
        other.reset(7)
        again = sim.execute(traj[:1], goals[:1], mode='physics').end_states
        np.testing.assert_array_equal(alone, again)
    finally:
        other.close()


def test_kinematic_and_physics_modes_agree_on_demonstrations(sim, demos):
    traj, goals = demos
    kin = sim.execute(traj, goals)
    phys = sim.execute(traj, goals, mode='physics')
    dp = np.linalg.norm(kin.end_states[:, :3] - phys.end_states[:, :3], axis=1)
    dyaw = np.abs(contracts.wrap_angle(kin.end_states[:, 5] - phys.end_states[:, 5]))
    assert dp.max() < PHYSICS_POSITION_TOLERANCE
    assert dyaw.max() < PHYSICS_YAW_TOLERANCE
    assert kin.success.all() and phys.success.all()
    assert not kin.item_status.any() and not phys.item_status.any()
    np.testing.assert_allclose(kin.rewards, 1.0, atol=1e-6)


def test_execute_uses_current_reset_when_no_task_states(sim, demos):
    traj, goals = demos
    sim.set_task_state(goals[0])
    res = sim.execute(traj[:2])
    assert res.success[0] and not res.success[1]


def test_bad_input_raises_value_error(sim, demos):
    traj, goals = demos
    with pytest.raises(ValueError, match='shape'):
        sim.execute(np.zeros((3, 79, 7), np.float32))
    with pytest.raises(ValueError, match='task states'):
        sim.execute(traj, goals[:2])
    with pytest.raises(ValueError, match='mode'):
        sim.execute(traj, goals, mode='dynamic')
    with pytest.raises(ValueError, match='seed'):
        sim.reset(-1)
    with pytest.raises(ValueError, match='seed'):
        sim.reset(1.5)
    with pytest.raises(ValueError, match='width'):
        sim.render(0, 10)
    with pytest.raises(ValueError, match='outside'):
        sim.set_task_state([0.9, 0.0, 0.0])
    with pytest.raises(ValueError, match='one trajectory'):
        sim.joint_path(traj)
    fresh = YumiSim()
    try:
        with pytest.raises(ValueError, match='reset'):
            fresh.execute(traj)
    finally:
        fresh.close()


def test_joint_path_ends_at_the_goal(sim, demos):
    traj, goals = demos
    path = sim.joint_path(traj[0])
    assert path.shape == (80, 7)
    end = sim.kinematics.end_states(path[-1:])
    np.testing.assert_allclose(end[0, :2], goals[0, :2], atol=1e-6)


def _rendered_one_by_one(sim, seeds, width=None, height=None):
    out = []
    for s in seeds:
        sim.set_task_state(task.sample_task_state(s))
        out.append(sim.render(width, height))
    return np.stack(out)


@pytest.mark.parametrize('size', [(None, None), (64, 64), (320, 240)])
def test_reset_batch_images_equal_full_renders(sim, size):
    # reset_batch composites the object-only layer over the scene rendered without the object:
    # every pixel must equal TinyRenderer's render of the whole scene, over the whole patch
    seeds = list(range(500, 560)) if size == (None, None) else list(range(40))
    images, _ = sim.reset_batch(seeds, True, *size)
    np.testing.assert_array_equal(images, _rendered_one_by_one(sim, seeds, *size))
    np.testing.assert_array_equal(sim.task_state, task.sample_task_state(seeds[-1]))


def test_reset_batch_composite_respects_occlusion_by_the_arm(demos):
    # a camera behind and above the arm, so that the gripper at home hides part of the object
    # in some scenes: the depth test of the composite must keep the arm in front
    other = YumiSim(camera_eye=(0.05, -0.15, 0.75), camera_target=(0.35, -0.15, 0.0))
    try:
        seeds = list(range(80))
        images, states = other.reset_batch(seeds)
        np.testing.assert_array_equal(images, _rendered_one_by_one(other, seeds))
        view, proj = other._matrices(other.width, other.height)
        other._bc.resetBasePositionAndOrientation(other.object, (0.0, 0.0, -100.0),
                                                  (0, 0, 0, 1))
        rest_depth = np.asarray(other._bc.getCameraImage(
            other.width, other.height, view, proj, shadow=0,
            renderer=pybullet.ER_TINY_RENDERER)[3], dtype=np.float32).reshape(
                other.height, other.width)
        hidden = 0
        for z in states:
            _, depth, mask = other._object_layer(z, other.width, other.height, view, proj)
            hidden += int((mask & (depth >= rest_depth)).sum())
        assert hidden > 50  # the test exercises occluded object pixels
        # after a physics episode (the arm moved and came back) the batch still matches
        traj, goals = demos
        other.execute(traj[:1], goals[:1], mode='physics')
        again, _ = other.reset_batch(seeds[:10])
        np.testing.assert_array_equal(again, images[:10])
    finally:
        other.close()
