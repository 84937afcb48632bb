"""The YuMi picking scene (paper Section 6.1) in pybullet: reset, camera, batched execution.

:class:`YumiSim` owns one pybullet DIRECT client (``pybullet_utils.bullet_client``; every call goes
to that client), so several simulators in one process do not interfere.  The scene: YuMi from
rtb-data 1.1.0 with coarse meshes (:mod:`yumi_sim_bridge.urdf_model`), standing on a table whose
top is at z = TABLE_TOP_Z; the right arm starts every episode at ``contracts.HOME_POSE``, the left
arm is parked at :data:`LEFT_PARK_POSE`; a red box (:data:`task.OBJECT_SIZE`) lies at the task
state; a fixed camera looks at the task patch from the front.

Execution (docs/design.md "Execution") of (N, 7, 79) joint-velocity trajectories:

* ``mode='kinematic'`` (default): exact, vectorised integration with joint-limit clipping and
  batched FK (:func:`kinematics.execute_kinematic`); pybullet is not involved.
* ``mode='physics'``: pybullet velocity control of the right arm at PHYSICS_HZ, each 0.1 s step
  commanding qdot_t with the URDF effort limit; steps whose velocities are all zero (the padding)
  hold position with position control.  Gravity is off by default (the source URDF's masses are
  placeholders); contacts are disabled, so the arm passes through table and object and the
  table check is the kinematic one applied to the measured joint path.

The ROS node (later) only converts messages and calls this class.
"""
from __future__ import annotations

from dataclasses import dataclass
import logging
import math
from typing import Sequence

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from latent_policy_common import contracts
from yumi_sim_bridge import kinematics, task, urdf_model
from yumi_sim_bridge.reward import check_task_states, reward

LOG = logging.getLogger(__name__)

# Left arm, chain order (axes 1, 2, 7, 3, 4, 5, 6): ABB's calibration-like folded pose, kept clear
# of the camera's view of the patch.
LEFT_JOINT_NAMES = tuple(n[:-1] + 'l' for n in contracts.JOINT_NAMES)
LEFT_PARK_POSE = np.deg2rad(np.array([0.0, -130.0, 135.0, 30.0, 0.0, 40.0, 0.0]))

# Table: a box whose top is the plane z = TABLE_TOP_Z (the robot base stands on it).
TABLE_HALF_EXTENTS = (0.55, 0.55, 0.02)
TABLE_CENTER = (0.15, -0.05, contracts.TABLE_TOP_Z - TABLE_HALF_EXTENTS[2])
TABLE_RGBA = (0.82, 0.71, 0.55, 1.0)
OBJECT_RGBA = (0.9, 0.1, 0.1, 1.0)

# Camera (OpenGL look-at, vertical field of view): in front of the robot, looking back and down
# at the task patch low enough that every line of sight to the patch passes under the gripper at
# HOME_POSE (no occlusion); the patch fills about 85 x 45 px of a 128 x 128 image.
CAMERA_EYE = (1.0, -0.15, 0.62)
CAMERA_TARGET = (0.31, -0.15, 0.0)
CAMERA_UP = (0.0, 0.0, 1.0)
CAMERA_FOV_DEG = 30.0
CAMERA_NEAR = 0.05
CAMERA_FAR = 3.0
CAMERA_FRAME_ID = 'yumi_camera_optical'
DEFAULT_WIDTH = 128
DEFAULT_HEIGHT = 128
MAX_IMAGE_SIDE = 4096

_OBJECT_AWAY = (0.0, 0.0, -100.0)  # object position outside every view (reset_batch)

PHYSICS_HZ = 240  # pybullet's default time step
MODES = ('kinematic', 'physics')


@dataclass
class ExecutionResult:
    """Outcome of :meth:`YumiSim.execute` for a batch of N trajectories."""

    end_states: np.ndarray       # (N, 6) float64 (x, y, z, roll, pitch, yaw), kinematics docstring
    rewards: np.ndarray          # (N,) float64 in (0, 1], reward.reward
    success: np.ndarray          # (N,) bool, reward.reward
    item_status: np.ndarray      # (N,) uint8: 1 joint-limit clipped, 2 TCP below table top
    final_positions: np.ndarray  # (N, 7) float64 joint positions at the end


def _check_size(width: int | None, height: int | None, default_width: int = DEFAULT_WIDTH,
                default_height: int = DEFAULT_HEIGHT) -> tuple[int, int]:
    w = default_width if width is None else width
    h = default_height if height is None else height
    for name, v in (('width', w), ('height', h)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not (
                1 <= v <= MAX_IMAGE_SIDE):
            raise ValueError(f'image {name} must be an integer in [1, {MAX_IMAGE_SIDE}]; '
                             f'got {v!r}')
    return int(w), int(h)


def camera_intrinsics(width: int, height: int) -> np.ndarray:
    """Pinhole K (3, 3) of the camera at a resolution (square pixels, vertical FOV)."""
    fy = (height / 2.0) / math.tan(math.radians(CAMERA_FOV_DEG) / 2.0)
    # Principal point in the ROS/OpenCV convention (pixel centres at integer coordinates).
    return np.array([[fy, 0.0, (width - 1) / 2.0], [0.0, fy, (height - 1) / 2.0],
                     [0.0, 0.0, 1.0]])


def camera_pose(eye=CAMERA_EYE, target=CAMERA_TARGET, up=CAMERA_UP
                ) -> tuple[np.ndarray, np.ndarray]:
    """World pose of the optical frame (z forward, x right, y down): position, quaternion xyzw."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return eye, quaternion_from_matrix(np.stack([x, y, z], axis=1))


def quaternion_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    m = np.asarray(rot, dtype=np.float64)
    # Shepperd's method: branch on the largest of w, x, y, z for numerical stability.
    diag = np.array([np.trace(m), m[0, 0], m[1, 1], m[2, 2]])
    i = int(np.argmax(diag))
    if i == 0:
        w = math.sqrt(1.0 + diag[0]) / 2.0
        q = [(m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w),
             (m[1, 0] - m[0, 1]) / (4 * w), w]
    else:
        a, b, c = (i - 1, i % 3, (i + 1) % 3)
        v = math.sqrt(max(1.0 + 2.0 * m[a, a] - np.trace(m), 0.0)) / 2.0
        q = [0.0, 0.0, 0.0, (m[c, b] - m[b, c]) / (4 * v)]
        q[a] = v
        q[b] = (m[b, a] + m[a, b]) / (4 * v)
        q[c] = (m[c, a] + m[a, c]) / (4 * v)
    out = np.array(q)
    return out if out[3] >= 0 else -out


class YumiSim:
    """One independent YuMi picking scene (pybullet DIRECT).

    Args:
        width, height: default image size (128 x 128 policy input; 640 x 480 for display).
        gravity: physics mode under gravity (-9.81 m/s^2, both arms position-held otherwise).
        physics_hz: physics mode time step rate; must divide into whole steps per 0.1 s.
        urdf_cache: where to write the generated URDF (default: urdf_model.cache_dir()).
        kinematic_threads: threads of the kinematic execution (results do not depend on it).
        camera_eye, camera_target: the fixed camera's position and look-at point (world, m);
            the defaults see the whole task patch unoccluded by the arm at HOME_POSE.
    """

    def __init__(self, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                 gravity: bool = False, physics_hz: int = PHYSICS_HZ,
                 urdf_cache: str | None = None, kinematic_threads: int = 1,
                 camera_eye: Sequence[float] = CAMERA_EYE,
                 camera_target: Sequence[float] = CAMERA_TARGET):
        self.width, self.height = _check_size(width, height)
        self.camera_eye = tuple(float(v) for v in camera_eye)
        self.camera_target = tuple(float(v) for v in camera_target)
        if len(self.camera_eye) != 3 or len(self.camera_target) != 3 or not all(
                math.isfinite(v) for v in self.camera_eye + self.camera_target):
            raise ValueError('camera_eye and camera_target must be 3 finite numbers each')
        if np.allclose(self.camera_eye, self.camera_target):
            raise ValueError('camera_eye and camera_target must differ')
        if kinematic_threads < 1:
            raise ValueError(f'kinematic_threads must be >= 1; got {kinematic_threads}')
        self.kinematic_threads = int(kinematic_threads)
        substeps = physics_hz * contracts.DT
        if physics_hz <= 0 or abs(substeps - round(substeps)) > 1e-9:
            raise ValueError(f'physics_hz must be a positive multiple of {1 / contracts.DT:g}; '
                             f'got {physics_hz}')
        self.physics_hz = int(physics_hz)
        self.substeps = int(round(substeps))
        self.gravity = bool(gravity)
        self.urdf_path = urdf_model.generated_urdf(urdf_cache)
        self.kinematics = kinematics.ArmKinematics(urdf_model.right_arm_chain(self.urdf_path))
        self._bc = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._object_bc = None  # the object-only client of reset_batch (made on first use)
        self._closed = False
        self._build_scene()
        self._task_state: np.ndarray | None = None

    # --- scene ---------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        bc = self._bc
        bc.resetSimulation()
        bc.setTimeStep(1.0 / self.physics_hz)
        bc.setGravity(0.0, 0.0, -9.81 if self.gravity else 0.0)
        self.robot = bc.loadURDF(str(self.urdf_path), useFixedBase=True,
                                 flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        joints, links = {}, {}
        for i in range(bc.getNumJoints(self.robot)):
            info = bc.getJointInfo(self.robot, i)
            joints[info[1].decode()] = i
            links[info[12].decode()] = i
        self.arm_joints = [joints[n] for n in contracts.JOINT_NAMES]
        self.left_joints = [joints[n] for n in LEFT_JOINT_NAMES]
        self.tcp_link = links[urdf_model.TCP_LINK]
        self.efforts = np.array([bc.getJointInfo(self.robot, j)[10] for j in self.arm_joints])
        # No contacts anywhere: the kinematic table check is the reference (module docstring).
        for link in range(-1, bc.getNumJoints(self.robot)):
            bc.setCollisionFilterGroupMask(self.robot, link, 0, 0)
        table_vis = bc.createVisualShape(pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS,
                                         rgbaColor=TABLE_RGBA)
        self.table = bc.createMultiBody(0.0, -1, table_vis, TABLE_CENTER)
        half = [s / 2.0 for s in task.OBJECT_SIZE]
        obj_vis = bc.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=OBJECT_RGBA)
        obj_col = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        self.object = bc.createMultiBody(0.0, obj_col, obj_vis, (0.3, -0.15, half[2]))
        bc.setCollisionFilterGroupMask(self.object, -1, 0, 0)
        self._set_arm_home()
        # Every physics episode starts from this saved state, so an episode does not depend on
        # the ones before it (solver warm starts included).
        self._home_state = bc.saveState()

    def _set_arm_home(self) -> None:
        for j, q in zip(self.arm_joints, contracts.HOME_POSE):
            self._bc.resetJointState(self.robot, j, float(q), 0.0)
        for j, q in zip(self.left_joints, LEFT_PARK_POSE):
            self._bc.resetJointState(self.robot, j, float(q), 0.0)

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if not self._closed:
            self._bc.disconnect()
            if self._object_bc is not None:
                self._object_bc.disconnect()
            self._closed = True

    def __enter__(self) -> YumiSim:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError('this YumiSim is closed')

    @property
    def task_state(self) -> np.ndarray | None:
        """The current object's (x, y, yaw), or None before the first reset."""
        return None if self._task_state is None else self._task_state.copy()

    @property
    def object_pose(self):
        """The current object's pose (position xyz, quaternion xyzw) or None."""
        return None if self._task_state is None else task.object_pose(self._task_state)

    # --- reset and camera ----------------------------------------------------------------------
    def set_task_state(self, task_state: np.ndarray) -> None:
        """Place the object at a task state (x, y, yaw) and the arm at home."""
        self._check_open()
        z = task.check_task_state(task_state)
        pos, quat = task.object_pose(z)
        self._bc.resetBasePositionAndOrientation(self.object, pos, quat)
        self._set_arm_home()
        self._task_state = z

    def reset(self, seed: int, width: int | None = None, height: int | None = None):
        """Draw the object pose from ``seed`` and render the observation.

        Returns (image (H, W, 3) uint8, (position xyz, quaternion xyzw), task state (x, y, yaw)).
        The task state is ``task.sample_task_state(seed)``, a pure function of the seed.
        """
        w, h = _check_size(width, height, self.width, self.height)
        z = task.sample_task_state(seed)
        self.set_task_state(z)
        return self.render(w, h), task.object_pose(z), z.copy()

    def reset_batch(self, seeds: Sequence[int], render: bool = True, width: int | None = None,
                    height: int | None = None):
        """Task states for many seeds, with their images when ``render``.

        Returns (images (N, H, W, 3) uint8 or None, task states (N, 3)); the scene is left at the
        last seed's state.
        """
        w, h = _check_size(width, height, self.width, self.height)
        states = task.sample_task_states(seeds)
        if not render:
            return None, states
        images = np.empty((states.shape[0], h, w, 3), dtype=np.uint8)
        if states.shape[0] == 0:
            return images, states
        # Only the object differs between the scenes of a batch: the rest (table, arm at home,
        # left arm parked) is rendered once without the object, and each scene's object once in
        # a client that holds only the object (_object_layer).  A pixel shows the object where
        # its depth is below the rest's, as in TinyRenderer's z-buffer: the images equal
        # render() of each scene (tests/yumi_sim_bridge/test_sim_scene.py), at ~1/10 the cost.
        self.set_task_state(states[0])
        self._bc.resetBasePositionAndOrientation(self.object, _OBJECT_AWAY, (0.0, 0.0, 0.0, 1.0))
        view, proj = self._matrices(w, h)
        rest = self._bc.getCameraImage(w, h, view, proj, shadow=0,
                                       renderer=pybullet.ER_TINY_RENDERER,
                                       flags=pybullet.ER_NO_SEGMENTATION_MASK)
        rest_rgb = np.asarray(rest[2], dtype=np.uint8).reshape(h, w, 4)[:, :, :3]
        rest_depth = np.asarray(rest[3], dtype=np.float32).reshape(h, w)
        for i, z in enumerate(states):
            rgb, depth, mask = self._object_layer(z, w, h, view, proj)
            images[i] = rest_rgb
            front = mask & (depth < rest_depth)
            images[i][front] = rgb[front]
        self.set_task_state(states[-1])
        return images, states

    def _object_layer(self, task_state: np.ndarray, width: int, height: int, view, proj):
        """RGB, depth and coverage (H, W) of the object alone at ``task_state`` (TinyRenderer,
        the scene's camera), from a second pybullet client holding only the object."""
        if self._object_bc is None:
            bc = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
            half = [v / 2.0 for v in task.OBJECT_SIZE]
            vis = bc.createVisualShape(pybullet.GEOM_BOX, halfExtents=half,
                                       rgbaColor=OBJECT_RGBA)
            self._object_bc, self._object_alone = bc, bc.createMultiBody(0.0, -1, vis)
        bc = self._object_bc
        pos, quat = task.object_pose(task_state)
        bc.resetBasePositionAndOrientation(self._object_alone, pos, quat)
        out = bc.getCameraImage(width, height, view, proj, shadow=0,
                                renderer=pybullet.ER_TINY_RENDERER)
        rgb = np.asarray(out[2], dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
        depth = np.asarray(out[3], dtype=np.float32).reshape(height, width)
        mask = np.asarray(out[4]).reshape(height, width) == self._object_alone
        return rgb, depth, mask

    def _matrices(self, width: int, height: int) -> tuple[list[float], list[float]]:
        view = self._bc.computeViewMatrix(self.camera_eye, self.camera_target, CAMERA_UP)
        proj = self._bc.computeProjectionMatrixFOV(CAMERA_FOV_DEG, width / height, CAMERA_NEAR,
                                                   CAMERA_FAR)
        return view, proj

    def render(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        """RGB uint8 (H, W, 3) image of the scene from the fixed camera (TinyRenderer)."""
        self._check_open()
        w, h = _check_size(width, height, self.width, self.height)
        view, proj = self._matrices(w, h)
        out = self._bc.getCameraImage(w, h, view, proj, shadow=0,
                                      renderer=pybullet.ER_TINY_RENDERER,
                                      flags=pybullet.ER_NO_SEGMENTATION_MASK)
        rgba = np.asarray(out[2], dtype=np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(rgba[:, :, :3])

    def render_arm(self, positions: np.ndarray, width: int | None = None,
                   height: int | None = None) -> np.ndarray:
        """The camera image with the right arm at joint ``positions`` (7, chain order); the arm
        is back at home afterwards, so execution and later images are unaffected."""
        self._check_open()
        q = np.asarray(positions, dtype=np.float64).reshape(-1)
        if q.shape != (contracts.NUM_JOINTS,) or not np.all(np.isfinite(q)):
            raise ValueError(f'positions must be {contracts.NUM_JOINTS} finite values')
        for j, v in zip(self.arm_joints, q):
            self._bc.resetJointState(self.robot, j, float(v), 0.0)
        try:
            return self.render(width, height)
        finally:
            self._set_arm_home()

    def camera_info(self, width: int | None = None, height: int | None = None) -> dict:
        """Everything sensor_msgs/CameraInfo needs, plus the camera's world pose.

        K, R, P row-major (9, 9, 12 values), no distortion ('plumb_bob', D = 0).
        """
        w, h = _check_size(width, height, self.width, self.height)
        k = camera_intrinsics(w, h)
        p = np.zeros((3, 4))
        p[:, :3] = k
        pos, quat = camera_pose(self.camera_eye, self.camera_target)
        return {
            'width': w, 'height': h, 'frame_id': CAMERA_FRAME_ID,
            'distortion_model': 'plumb_bob', 'd': [0.0] * 5,
            'k': k.reshape(-1).tolist(), 'r': np.eye(3).reshape(-1).tolist(),
            'p': p.reshape(-1).tolist(),
            'position': pos.tolist(), 'orientation_xyzw': quat.tolist(),
        }

    # --- execution -----------------------------------------------------------------------------
    def _task_states_for(self, task_states: np.ndarray | None, n: int) -> np.ndarray:
        if task_states is None:
            if self._task_state is None:
                raise ValueError('no task states given and no reset() done yet')
            return np.broadcast_to(self._task_state, (n, 3)).copy()
        z = check_task_states(task_states)
        if z.shape[0] != n:
            raise ValueError(f'{n} trajectories but {z.shape[0]} task states')
        return z

    def execute(self, trajectories: np.ndarray, task_states: np.ndarray | None = None,
                mode: str = 'kinematic', check_table: bool = True) -> ExecutionResult:
        """Execute (N, 7, 79) joint-velocity trajectories from HOME_POSE; score them.

        ``task_states`` (N, 3) gives each trajectory's object; None uses the current reset's.
        ``mode`` is 'kinematic' (default) or 'physics' (module docstring).  ``check_table``
        (kinematic mode) computes the below-table bit; skip it for raw throughput.
        """
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}; got {mode!r}')
        traj = contracts.check_trajectories(trajectories)
        z = self._task_states_for(task_states, traj.shape[0])
        if mode == 'kinematic':
            res = kinematics.execute_kinematic(self.kinematics, traj, check_table=check_table,
                                               threads=self.kinematic_threads)
            final, end_states, status = res.final_positions, res.end_states, res.item_status
        else:
            self._check_open()
            final, end_states, status = self._execute_physics(traj)
        rewards, success = reward(end_states, z)
        return ExecutionResult(end_states=end_states, rewards=rewards, success=success,
                               item_status=status, final_positions=final)

    def _execute_physics(self, traj: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        bc, robot, joints = self._bc, self.robot, self.arm_joints
        n = traj.shape[0]
        final = np.empty((n, contracts.NUM_JOINTS))
        end_states = np.empty((n, contracts.END_STATE_DIM))
        status = np.zeros(n, dtype=np.uint8)
        forces = self.efforts.tolist()
        left_forces = [1e3] * len(self.left_joints)
        measured = np.empty((contracts.NUM_STEPS, contracts.NUM_JOINTS))
        for i in range(n):
            bc.restoreState(self._home_state)
            if self.gravity:
                bc.setJointMotorControlArray(robot, self.left_joints, pybullet.POSITION_CONTROL,
                                             targetPositions=LEFT_PARK_POSE.tolist(),
                                             forces=left_forces)
            for t in range(contracts.NUM_STEPS):
                qdot = traj[i, :, t]
                if np.any(qdot != 0.0):
                    bc.setJointMotorControlArray(robot, joints, pybullet.VELOCITY_CONTROL,
                                                 targetVelocities=qdot.tolist(), forces=forces)
                else:  # zero-padded step: hold the position reached
                    hold = [s[0] for s in bc.getJointStates(robot, joints)]
                    bc.setJointMotorControlArray(robot, joints, pybullet.POSITION_CONTROL,
                                                 targetPositions=hold,
                                                 targetVelocities=[0.0] * len(joints),
                                                 forces=forces)
                for _ in range(self.substeps):
                    bc.stepSimulation()
                measured[t] = [s[0] for s in bc.getJointStates(robot, joints)]
            link = bc.getLinkState(robot, self.tcp_link, computeForwardKinematics=True)
            rot = np.array(bc.getMatrixFromQuaternion(link[5])).reshape(1, 3, 3)
            end_states[i] = kinematics.end_state_from_transform(np.array([link[4]]), rot)[0]
            final[i] = measured[-1]
            if np.any(self.kinematics.tcp_height(measured) < contracts.TABLE_TOP_Z):
                status[i] |= kinematics.STATUS_BELOW_TABLE
        # The joint-limit bit describes the command: would kinematic execution clip it?
        clipped = kinematics.execute_kinematic(self.kinematics, traj, check_table=False)
        status |= clipped.item_status & kinematics.STATUS_JOINT_LIMIT
        bc.restoreState(self._home_state)  # arm home, motors reset ...
        if self._task_state is not None:  # ... and the object back where the reset put it
            pos, quat = task.object_pose(self._task_state)
            bc.resetBasePositionAndOrientation(self.object, pos, quat)
        return final, end_states, status

    def joint_path(self, trajectory: np.ndarray) -> np.ndarray:
        """(80, 7) joint positions q_0..q_79, 0.1 s apart, of one trajectory (kinematic).

        Joints in contracts.JOINT_NAMES order; for publishing a motion as JointState messages
        (the left arm stays at LEFT_PARK_POSE).
        """
        return kinematics.joint_path(trajectory)
