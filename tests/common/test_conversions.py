"""Round trips of the pure message <-> numpy conversions and the data contract checks."""
from __future__ import annotations

import numpy as np
import pytest

from latent_policy_common import contracts
from latent_policy_common import conversions as cv
from latent_policy_common.dataset import Dataset, load_dataset, save_dataset


@pytest.mark.graph  # builds ROS messages
def test_tensor_round_trip():
    a = np.random.default_rng(0).normal(size=(4, 7, 79)).astype(np.float32)
    back = cv.msg_to_tensor(cv.tensor_to_msg(a))
    assert back.shape == a.shape and np.array_equal(back, a)


@pytest.mark.graph  # builds ROS messages
def test_tensor_shape_mismatch_rejected():
    msg = cv.tensor_to_msg(np.zeros((2, 3), np.float32))
    msg.shape = [4, 3]
    with pytest.raises(ValueError, match='does not match'):
        cv.msg_to_tensor(msg)


@pytest.mark.graph  # builds ROS messages
def test_image_round_trip():
    img = np.random.default_rng(1).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    msg = cv.image_to_msg(img)
    assert (msg.height, msg.width, msg.step, msg.encoding) == (48, 64, 192, 'rgb8')
    assert np.array_equal(cv.msg_to_image(msg), img)


@pytest.mark.graph  # builds ROS messages
def test_joint_trajectory_round_trip_and_timing():
    traj = np.random.default_rng(2).normal(size=contracts.TRAJECTORY_SHAPE).astype(np.float32)
    msg = cv.trajectory_to_joint_trajectory(traj)
    assert msg.joint_names == list(contracts.JOINT_NAMES)
    assert len(msg.points) == contracts.NUM_STEPS
    last = msg.points[-1].time_from_start
    assert last.sec + last.nanosec * 1e-9 == pytest.approx(contracts.NUM_STEPS * contracts.DT)
    assert np.allclose(cv.joint_trajectory_to_array(msg), traj)


def test_flat_trajectories_validated():
    n = 3
    flat = cv.to_float32_list(np.zeros(n * contracts.TRAJECTORY_DIM))
    assert cv.trajectories_from_flat(flat, n, 7, 79).shape == (n, 7, 79)
    with pytest.raises(ValueError, match='do not make'):
        cv.trajectories_from_flat(flat, n + 1, 7, 79)
    with pytest.raises(ValueError, match='shape must be'):
        cv.trajectories_from_flat(flat, n, 79, 7)
    with pytest.raises(ValueError, match='empty'):
        cv.trajectories_from_flat(cv.to_float32_list(np.zeros(0)), 0, 7, 79)
    bad = np.zeros((n, 7, 79), np.float32)
    bad[1, 2, 3] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        cv.trajectories_from_flat(cv.to_float32_list(bad), n, 7, 79)


def test_dataset_round_trip_refuses_overwrite_and_detects_corruption(tmp_path):
    rng = np.random.default_rng(3)
    n = 5
    ds = Dataset(trajectories=rng.normal(size=(n, 7, 79)).astype(np.float32),
                 goals=rng.normal(size=(n, 3)), end_states=rng.normal(size=(n, 6)),
                 active_steps=np.full(n, 40, np.int32), metadata={'seed': 3})
    path = save_dataset(tmp_path / 'ds', ds)
    back = load_dataset(path)
    assert np.array_equal(back.trajectories, ds.trajectories)
    assert back.metadata['seed'] == 3 and back.metadata['size'] == n
    with pytest.raises(FileExistsError):
        save_dataset(path, ds)
    arr = np.load(path / 'trajectories.npy')
    arr[0, 0, 0] += 1
    np.save(path / 'trajectories.npy', arr)
    with pytest.raises(ValueError, match='sha256'):
        load_dataset(path)


@pytest.mark.graph  # builds ROS messages
def test_camera_info_and_pose_round_trip():
    from yumi_sim_bridge.simulator import CAMERA_EYE, CAMERA_TARGET, camera_pose
    info = {'frame_id': 'camera', 'width': 64, 'height': 48, 'distortion_model': 'plumb_bob',
            'd': [0.0] * 5, 'k': list(np.arange(9.0)), 'r': list(np.eye(3).ravel()),
            'p': list(np.arange(12.0))}
    msg = cv.camera_info_msg(info)
    assert (msg.width, msg.height, msg.header.frame_id) == (64, 48, 'camera')
    assert cv.camera_info_from_msg(msg) == info
    pos, quat = camera_pose(CAMERA_EYE, CAMERA_TARGET)
    p, q = cv.pose_to_arrays(cv.pose_msg(pos, quat))
    np.testing.assert_array_equal(p, pos)
    np.testing.assert_array_equal(q, quat)
