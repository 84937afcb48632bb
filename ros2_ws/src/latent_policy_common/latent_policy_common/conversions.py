"""Pure message <-> numpy conversions shared by the nodes (round-trip tested).

This module and the node plumbing (``node_runtime``, ``managed``, ``peers``) are the only
ROS-facing parts of latent_policy_common; they import message classes (this one: no rclpy) and
are used by node modules only, never by cores.
Batched arrays travel as flat float32[] with their shape (docs/design.md "Graph");
``array.array('f', a.tobytes())`` is ~300x faster than assigning a numpy array to a field
(shared/notes/ros2-from-wheels.md).

The message classes are imported by the builders that make them (each import says 'deferred:
ROS-free readers'): the offline replay (``evaluator.offline``, via evaluator.ros_conversions)
uses this module's readers with rclpy and every message package blocked
(tests/common/test_import_graph.py), so a message import at the top would break it.
"""
from __future__ import annotations

import array
from typing import Sequence

import numpy as np

from latent_policy_common import contracts


def to_float32_list(a: np.ndarray) -> array.array:
    """Fast conversion for a ``float32[]`` field."""
    return array.array('f', np.ascontiguousarray(a, dtype=np.float32).tobytes())


def to_float64_list(a: np.ndarray) -> array.array:
    """Fast conversion for a ``float64[]`` field."""
    return array.array('d', np.ascontiguousarray(a, dtype=np.float64).tobytes())


def from_float_field(field, dtype=np.float32) -> np.ndarray:
    """A ``float32[]`` / ``float64[]`` field (array.array or list) as a numpy array (copy-free
    where the field is an array.array)."""
    if isinstance(field, array.array):
        return np.frombuffer(field, dtype=dtype)
    return np.asarray(field, dtype=dtype)


def tensor_to_msg(a: np.ndarray, msg=None):
    """numpy array -> latent_policy_msgs/Float32Tensor."""
    from latent_policy_msgs.msg import Float32Tensor  # deferred: ROS-free readers
    msg = msg if msg is not None else Float32Tensor()
    a = np.asarray(a)
    msg.shape = [int(s) for s in a.shape]
    msg.data = to_float32_list(a)
    return msg


def msg_to_tensor(msg) -> np.ndarray:
    """latent_policy_msgs/Float32Tensor -> numpy float32 array of its shape."""
    data = from_float_field(msg.data, np.float32)
    shape = tuple(int(s) for s in msg.shape)
    if int(np.prod(shape)) != data.size:
        raise ValueError(f'Float32Tensor shape {shape} does not match {data.size} values')
    return data.reshape(shape)


def trajectories_from_flat(data, n: int, num_joints: int, num_steps: int) -> np.ndarray:
    """A flat ``float32[]`` batch with its declared shape -> validated (N, 7, 79) float32."""
    if (num_joints, num_steps) != contracts.TRAJECTORY_SHAPE:
        raise ValueError(f'trajectory shape must be {contracts.TRAJECTORY_SHAPE}, got '
                         f'({num_joints}, {num_steps})')
    flat = from_float_field(data, np.float32)
    if n == 0 or flat.size == 0:
        raise ValueError('empty trajectory batch')
    if flat.size != n * contracts.TRAJECTORY_DIM:
        raise ValueError(f'{flat.size} values do not make {n} trajectories of '
                         f'{contracts.TRAJECTORY_DIM}')
    return contracts.check_trajectories(flat.reshape(n, *contracts.TRAJECTORY_SHAPE))


def image_to_msg(img: np.ndarray, stamp=None, frame_id: str = 'camera', msg=None):
    """(H, W, 3) uint8 RGB -> sensor_msgs/Image (rgb8)."""
    from sensor_msgs.msg import Image  # deferred: ROS-free readers
    msg = msg if msg is not None else Image()
    img = np.ascontiguousarray(img, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f'image must be (H, W, 3) uint8, got {img.shape}')
    msg.height, msg.width = int(img.shape[0]), int(img.shape[1])
    msg.encoding = 'rgb8'
    msg.is_bigendian = 0
    msg.step = msg.width * 3
    msg.data = img.tobytes()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def camera_info_msg(info: dict, stamp=None):
    """The simulator's camera model (``YumiSim.camera_info``: width, height, frame_id,
    distortion_model, d, k, r, p) -> sensor_msgs/CameraInfo."""
    from sensor_msgs.msg import CameraInfo  # deferred: ROS-free readers
    msg = CameraInfo()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = info['frame_id']
    msg.width, msg.height = int(info['width']), int(info['height'])
    msg.distortion_model = info['distortion_model']
    msg.d, msg.k, msg.r, msg.p = (list(map(float, info[f])) for f in ('d', 'k', 'r', 'p'))
    return msg


def camera_info_from_msg(msg) -> dict:
    """sensor_msgs/CameraInfo -> the dict ``camera_info_msg`` takes."""
    return {'frame_id': msg.header.frame_id, 'width': int(msg.width),
            'height': int(msg.height), 'distortion_model': msg.distortion_model,
            **{f: [float(v) for v in getattr(msg, f)] for f in ('d', 'k', 'r', 'p')}}


def msg_to_image(msg) -> np.ndarray:
    """sensor_msgs/Image (rgb8) -> (H, W, 3) uint8."""
    if msg.encoding != 'rgb8':
        raise ValueError(f'expected rgb8 image, got {msg.encoding!r}')
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    return buf.reshape(msg.height, msg.width, 3)


def images_from_flat(data, n: int, height: int, width: int) -> np.ndarray:
    buf = np.frombuffer(bytes(data), dtype=np.uint8)
    if buf.size != n * height * width * 3:
        raise ValueError(f'{buf.size} bytes do not make {n} images of {height}x{width}x3')
    return buf.reshape(n, height, width, 3)


def pose_msg(position: Sequence[float], quat_xyzw: Sequence[float], msg=None):
    """Position (m) and quaternion (x, y, z, w) -> geometry_msgs/Pose (``msg`` filled in
    place when given, e.g. a response field)."""
    if msg is None:
        from geometry_msgs.msg import Pose  # deferred: ROS-free readers
        msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in position)
    (msg.orientation.x, msg.orientation.y, msg.orientation.z,
     msg.orientation.w) = (float(v) for v in quat_xyzw)
    return msg


def pose_to_arrays(msg) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Pose -> (position (3,), quaternion x, y, z, w (4,))."""
    o = msg.orientation
    return (np.array([msg.position.x, msg.position.y, msg.position.z]),
            np.array([o.x, o.y, o.z, o.w]))


def pose2d_to_array(p) -> np.ndarray:
    return np.array([p.x, p.y, p.theta], dtype=np.float64)


def array_to_pose2d(z: Sequence[float], msg=None):
    from geometry_msgs.msg import Pose2D  # deferred: ROS-free readers
    msg = msg if msg is not None else Pose2D()
    msg.x, msg.y, msg.theta = (float(v) for v in z)
    return msg


def joint_state_msg(positions: np.ndarray, velocities: np.ndarray | None = None, stamp=None):
    """Right-arm sensor_msgs/JointState in chain order (contracts.JOINT_NAMES)."""
    from sensor_msgs.msg import JointState  # deferred: ROS-free readers
    msg = JointState()
    msg.name = list(contracts.JOINT_NAMES)
    msg.position = [float(v) for v in positions]
    if velocities is not None:
        msg.velocity = [float(v) for v in velocities]
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def trajectory_to_joint_trajectory(traj: np.ndarray, stamp=None):
    """(7, 79) velocities -> trajectory_msgs/JointTrajectory (velocities only, 0.1 s steps)."""
    from builtin_interfaces.msg import Duration  # deferred: ROS-free readers
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    traj = np.asarray(traj, dtype=np.float64)
    if traj.shape != contracts.TRAJECTORY_SHAPE:
        raise ValueError(f'trajectory must be {contracts.TRAJECTORY_SHAPE}, got {traj.shape}')
    msg = JointTrajectory()
    msg.joint_names = list(contracts.JOINT_NAMES)
    if stamp is not None:
        msg.header.stamp = stamp
    for t in range(contracts.NUM_STEPS):
        ns = round((t + 1) * contracts.DT * 1e9)
        pt = JointTrajectoryPoint()
        pt.velocities = traj[:, t].tolist()
        pt.time_from_start = Duration(sec=int(ns // 1_000_000_000),
                                      nanosec=int(ns % 1_000_000_000))
        msg.points.append(pt)
    return msg


def joint_trajectory_to_array(msg) -> np.ndarray:
    """trajectory_msgs/JointTrajectory (velocities) -> (7, 79) float32."""
    if list(msg.joint_names) != list(contracts.JOINT_NAMES):
        raise ValueError(f'joint names must be {contracts.JOINT_NAMES}')
    out = np.array([p.velocities for p in msg.points], dtype=np.float32).T
    if out.shape != contracts.TRAJECTORY_SHAPE:
        raise ValueError(f'expected {contracts.NUM_STEPS} points of {contracts.NUM_JOINTS} '
                         f'velocities, got {out.shape}')
    return out


def trajectory_to_controller_msg(traj: np.ndarray, positions: np.ndarray, stamp=None):
    """(7, 79) velocities and the (80, 7) joint path q_0..q_79 they integrate to ->
    trajectory_msgs/JointTrajectory as a ros2_control joint_trajectory_controller takes it:
    point k at time_from_start (k + 1) * DT with positions q_{k+1} and velocities qdot_k."""
    path = np.asarray(positions, dtype=np.float64)
    if path.shape != (contracts.NUM_STEPS + 1, contracts.NUM_JOINTS):
        raise ValueError(f'positions must be ({contracts.NUM_STEPS + 1}, '
                         f'{contracts.NUM_JOINTS}), got {path.shape}')
    msg = trajectory_to_joint_trajectory(traj, stamp)
    for k, pt in enumerate(msg.points):
        pt.positions = path[k + 1].tolist()
    return msg


def controller_msg_to_trajectory(msg) -> np.ndarray:
    """A controller JointTrajectory -> validated (7, 79) float32 velocities (the executed
    contract): joint names in chain order, 79 points of 7 finite velocities at (k + 1) * DT."""
    traj = joint_trajectory_to_array(msg)
    for k, pt in enumerate(msg.points):
        t = pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
        if abs(t - (k + 1) * contracts.DT) > 1e-6:
            raise ValueError(f'point {k} has time_from_start {t:.6f} s; expected '
                             f'{(k + 1) * contracts.DT:.1f} s (steps of {contracts.DT} s)')
        if len(pt.positions) not in (0, contracts.NUM_JOINTS):
            raise ValueError(f'point {k} has {len(pt.positions)} positions; expected 0 or '
                             f'{contracts.NUM_JOINTS}')
    return contracts.check_trajectories(traj)[0]
