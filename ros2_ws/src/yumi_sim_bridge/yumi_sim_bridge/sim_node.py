"""yumi_sim node: the simulated YuMi picking scene on the ROS graph (thin layer over YumiSim).

Services (relative names):
  reset_scene           latent_policy_msgs/ResetScene: seed -> image, object pose, task state z
  reset_scenes          latent_policy_msgs/ResetScenes: seeds -> images [N,H,W,3], task states
  execute_trajectories  latent_policy_msgs/ExecuteTrajectories: (N,7,79) joint velocities ->
                        end states, rewards, success, per-item status; ``as_motion`` (N = 1)
                        also plays it as a motion (the arm's configuration at every 0.1 s
                        step), replacing a running one, and answers when it ended
Topics:
  joint_states          sensor_msgs/JointState, right arm in chain order, at joint_state_rate
  camera/image_raw      sensor_msgs/Image (rgb8), on every reset_scene (publish_on_reset, or
                        the request's publish_image) and on request (publish_camera)
  camera/camera_info    sensor_msgs/CameraInfo, with every image
Service publish_camera (std_srvs/Trigger) renders the current scene and publishes it.
As a robot controller (the deployment graph, docs/design.md "Deployment"), with the topic
semantics of ros2_control's joint_trajectory_controller (yumi_sim_bridge.motion):
  right_arm_controller/joint_trajectory (sub)  trajectory_msgs/JointTrajectory: 79 points at
                        0.1 s with 7 velocities (positions optional), executed from HOME_POSE as
                        a motion in the current scene (joint_states at every step, camera image
                        before it and after a completed one).  A new trajectory *replaces* the
                        running one at its start time (header.stamp; zero = on receipt; one
                        that ends in the past is rejected); one with the seven joint names and
                        no points *stops* the motion where it is.  reset_scene / reset_scenes
                        stop a running motion and answer at once; so do deactivate and cleanup.
  scene_outcome (pub)   latent_policy_msgs/SceneOutcome, one per trajectory received
                        (trajectory_stamp = its header.stamp): STATUS_OK with the reward,
                        success and end state of the whole trajectory once its motion completed
                        (steps_executed 79); STATUS_PREEMPTED (replaced by a newer trajectory)
                        or STATUS_STOPPED (an empty trajectory, a reset, deactivate) with those
                        of the motion as far as it ran: the trajectory with zero velocity from
                        the halt on, executed in the same mode and scene, so end_state is where
                        the arm halted (steps_executed < 79; a trajectory replaced before its
                        start time has steps_executed 0 and no end state); STATUS_REJECTED
                        and the reason for a malformed one (nothing moved).  An empty (stop)
                        trajectory gets no outcome of its own.
Managed node (latent_policy_common.managed): configure builds the pybullet scene, cleanup frees
it; services and topics work while active; ``autostart`` (default true) configures and activates
at start-up; diagnostics on /diagnostics at 1 Hz.
Batched reset_scenes returns its images in the response and publishes none.
Malformed requests get STATUS_INVALID_REQUEST and the reason; the node keeps serving.

Limits per request (read-only parameters, docs/design.md "Limits"; a request over one is answered
STATUS_INVALID_REQUEST naming the limit and its parameter), chosen so that one request answers
within a few seconds on one idle core: ``max_trajectories`` 16384 kinematic trajectories (about
1.5 s), ``max_physics_trajectories`` 16 in physics mode (pybullet steps each one: about 0.13 s
each), ``max_image_pixels`` 1048576 per image (1024 x 1024: about 1 s to render) and
``max_batch_pixels`` 4194304 over all images of one reset_scenes (256 images of 128 x 128),
``max_scenes`` 4096 seeds.  Task states must lie in the task patch, as reset_scene's do.
All services share one pybullet client and take it one at a time (a lock: pybullet is not
thread-safe), so a cheap request waits for the batch before it, which the limits keep to a few
seconds; a motion holds no lock while it plays (its own thread), so nothing waits behind one
except an ``as_motion`` execute request, which answers once its motion ended.
Writable parameters (applied at run time, validated by on-set callbacks): joint_state_rate,
motion_realtime, check_table, publish_on_reset, publish_camera_on_motion; every other
parameter is read-only.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from latent_policy_common import contracts
from latent_policy_common import conversions as cv
from latent_policy_common import graph_contract as gc
from latent_policy_common.managed import ManagedNode, run_managed_node
from latent_policy_common.node_runtime import declare, guarded, live_parameters, qos_profile
from latent_policy_msgs.msg import SceneOutcome
from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene, ResetScenes
from yumi_sim_bridge import kinematics, task
from yumi_sim_bridge.motion import COMPLETED, PREEMPTED, Motion, MotionPlayer
from yumi_sim_bridge.simulator import CAMERA_EYE, CAMERA_TARGET, MODES, YumiSim

# QoS of every stream: latent_policy_common.graph_contract (joint_states: reliable with a deep
# queue for the 80-state burst of a motion; a reliable publisher still serves best-effort
# (sensor-data) subscribers such as RViz).


class YumiSimNode(ManagedNode):

    task = 'simulated YuMi scene'

    def __init__(self):
        super().__init__('yumi_sim')
        self.seed = int(declare(self, 'seed', 0, 'Seed of the scene drawn at start-up',
                                read_only=True))
        self.mode = declare(self, 'execution_mode', 'kinematic',
                            f'Default execution mode: {" | ".join(MODES)}', read_only=True)
        if self.mode not in MODES:
            raise ValueError(f'execution_mode must be one of {MODES}; got {self.mode!r}')
        w = int(declare(self, 'image_width', 128, 'Observation image width (px)',
                        read_only=True))
        h = int(declare(self, 'image_height', 128, 'Observation image height (px)',
                        read_only=True))
        gravity = bool(declare(self, 'gravity', False, 'Physics mode under gravity',
                               read_only=True))
        rate = float(declare(self, 'joint_state_rate', 2.0, 'joint_states rate (Hz), 0 = off',
                             float_range=(0.0, 100.0)))
        self.motion_realtime = bool(declare(self, 'motion_realtime', True,
                                            'Pace as_motion joint states at 0.1 s per step'))
        self.check_table = bool(declare(self, 'check_table', True,
                                        'Compute the below-table item flag'))
        self.publish_on_reset = bool(declare(self, 'publish_on_reset', True,
                                             'Publish the camera image on every reset_scene'))
        eye = declare(self, 'camera_eye', list(CAMERA_EYE),
                      'Camera position in the world frame [x, y, z] (m)', read_only=True)
        target = declare(self, 'camera_target', list(CAMERA_TARGET),
                         'Point the camera looks at [x, y, z] (m)', read_only=True)
        self.sim_args = dict(width=w, height=h, gravity=gravity, camera_eye=eye,
                             camera_target=target)
        self.sim = None  # built by load() (lifecycle configure)
        self.lock = threading.Lock()  # one pybullet client: one caller at a time
        self.joint_pub = self.create_publisher(JointState, gc.JOINT_STATES.name,
                                               qos_profile(gc.JOINT_STATES))
        self.image_pub = self.create_publisher(Image, gc.CAMERA_IMAGE.name,
                                               qos_profile(gc.CAMERA_IMAGE))
        self.info_pub = self.create_publisher(CameraInfo, gc.CAMERA_INFO.name,
                                              qos_profile(gc.CAMERA_INFO))
        # Services run concurrently and take self.lock for pybullet; the controller topic's
        # messages are taken in order (their own group).
        self.player = MotionPlayer(self.publish_joint_state, self.on_motion_ended,
                                   contracts.HOME_POSE, realtime=self.motion_realtime)
        group = ReentrantCallbackGroup()
        self.create_service(ResetScene, gc.RESET_SCENE, guarded(self, self.on_reset),
                            callback_group=group)
        self.create_service(ResetScenes, gc.RESET_SCENES, guarded(self, self.on_reset_scenes),
                            callback_group=group)
        self.create_service(Trigger, gc.PUBLISH_CAMERA, guarded(self, self.on_publish_camera),
                            callback_group=group)
        self.create_service(ExecuteTrajectories, gc.EXECUTE_TRAJECTORIES,
                            guarded(self, self.on_execute),
                            callback_group=group)
        self.joint_timer = self.create_timer(1.0 / rate if rate > 0 else 1e9,
                                             self.publish_joint_state)
        self.init_controller(MutuallyExclusiveCallbackGroup())
        self.declare_limits()

    # --- lifecycle ------------------------------------------------------------------------
    def load(self) -> None:
        with self.lock:
            self.sim = YumiSim(**self.sim_args)
            self.sim.reset(self.seed)
            # compiled now (or loaded from numba's cache), not on the first request
            kinematics.compile_kernels(self.sim.kinematics)
        self.player.set_q(contracts.HOME_POSE)
        self.get_logger().info(f'yumi_sim ready: {self.sim.width}x{self.sim.height} images, '
                               f'{self.mode} execution, scene seed {self.seed}')

    def stop_motion(self, reason: str) -> None:
        """Stop the arm's motion (and drop a waiting one); returns once its outcome was
        published (a few ms in kinematic mode), so it precedes what the caller does next."""
        for m in self.player.stop(reason):
            m.done.wait(5.0)

    def on_deactivate(self, state):
        self.stop_motion('deactivate')
        return super().on_deactivate(state)

    def unload(self) -> None:
        self.stop_motion('cleanup')
        with self.lock:
            if self.sim is not None:
                self.sim.close()
            self.sim = None

    def diagnostic_values(self) -> dict:
        z = self.sim.task_state if self.sim is not None else None
        return {'execution_mode': self.mode, 'scene_seed': self.seed,
                'task_state': '' if z is None else ' '.join(f'{v:.4f}' for v in z)}

    # --- controller topic (the deployment graph) ------------------------------------------
    def init_controller(self, group) -> None:
        self.publish_camera_on_motion = bool(declare(
            self, 'publish_camera_on_motion', True,
            'Publish camera/image_raw before and after a controller trajectory'))
        self.outcome_pub = self.create_publisher(SceneOutcome, gc.SCENE_OUTCOME.name,
                                                 qos_profile(gc.SCENE_OUTCOME))
        self.create_subscription(JointTrajectory, gc.CONTROLLER_TRAJECTORY.name,
                                 self.on_controller_trajectory,
                                 qos_profile(gc.CONTROLLER_TRAJECTORY), callback_group=group)

    def on_controller_trajectory(self, msg: JointTrajectory) -> None:
        """A controller trajectory: replaces the running motion at its start time; an empty
        one stops it (module docstring)."""
        out = SceneOutcome(trajectory_stamp=msg.header.stamp, mode=self.mode)
        try:
            if len(msg.points) == 0:
                if list(msg.joint_names) != list(contracts.JOINT_NAMES):
                    raise ValueError(f'joint names must be {contracts.JOINT_NAMES} (an empty '
                                     'trajectory stops the motion)')
                if self.player.stop('an empty trajectory (stop)'):
                    self.get_logger().info('joint_trajectory: empty trajectory, motion stopped')
                return
            traj = cv.controller_msg_to_trajectory(msg)
            start = self.start_time(msg)
            with self.lock:
                z = self.sim.task_state
                if z is None:
                    raise ValueError('no scene: call reset_scene first')
                before = self.sim.render() if self.publish_camera_on_motion else None
                res = self.sim.execute(traj[None], None, mode=self.mode,
                                       check_table=self.check_table)
                path = self.sim.joint_path(traj)
        except ValueError as e:
            out.status, out.message = SceneOutcome.STATUS_REJECTED, str(e)
            self.health.record_refused(f'joint_trajectory rejected: {e}')
            self.get_logger().warning(f'joint_trajectory rejected: {e}')
            out.header.stamp = self.get_clock().now().to_msg()
            self.outcome_pub.publish(out)
            return
        if before is not None:
            self.publish_image(before, before.shape[1], before.shape[0])
        out.status, out.message = SceneOutcome.STATUS_OK, 'executed'
        out.end_state = cv.to_float64_list(res.end_states[0])
        out.reward, out.success = float(res.rewards[0]), bool(res.success[0])
        out.item_status = int(res.item_status[0])
        out.task_state = cv.array_to_pose2d(z)
        out.steps_executed = contracts.NUM_STEPS
        self.player.play(Motion(path, traj, start, payload=(out, np.array(z), time.monotonic())))

    def start_time(self, msg: JointTrajectory) -> float:
        """time.monotonic() at which the trajectory starts: its header.stamp (zero: now), as
        joint_trajectory_controller takes it; ValueError when it ends in the past."""
        stamp = msg.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            return time.monotonic()
        ahead = (stamp.sec + stamp.nanosec * 1e-9) - self.get_clock().now().nanoseconds * 1e-9
        if ahead + contracts.NUM_STEPS * contracts.DT < 0:
            raise ValueError(f'the trajectory starts at header.stamp {stamp.sec}.'
                             f'{stamp.nanosec:09d} and ends {-ahead:.1f} s - 7.9 s in the past '
                             '(stamp 0 starts it on receipt)')
        return time.monotonic() + ahead

    def on_motion_ended(self, m: Motion) -> None:
        """The player's report of a motion's end: the controller trajectory's outcome (none
        for an as_motion execute request, which answers itself)."""
        if m.payload is None:
            return
        out, z, received = m.payload
        if m.how == COMPLETED:
            if self.publish_camera_on_motion:
                with self.lock:
                    after = self.sim.render_arm(m.path[-1]) if self.sim is not None else None
                if after is not None:
                    self.publish_image(after, after.shape[1], after.shape[0])
            self.health.record_served(execute=time.monotonic() - received)
        else:
            out.status = (SceneOutcome.STATUS_PREEMPTED if m.how == PREEMPTED
                          else SceneOutcome.STATUS_STOPPED)
            out.steps_executed = m.executed
            out.message = (f'{m.how} by {m.reason} after {m.executed} of '
                           f'{contracts.NUM_STEPS} steps')
            out.end_state, out.reward, out.success, out.item_status = [], 0.0, False, 0
            if m.steps >= 0:
                with self.lock:
                    res = (self.sim.execute(m.halted_trajectory()[None], z[None], mode=self.mode,
                                            check_table=self.check_table)
                           if self.sim is not None else None)
                if res is not None:
                    out.end_state = cv.to_float64_list(res.end_states[0])
                    out.reward, out.success = float(res.rewards[0]), bool(res.success[0])
                    out.item_status = int(res.item_status[0])
            else:
                out.message += ' (replaced before its start time: the arm did not move)'
            self.get_logger().info(f'joint_trajectory {out.message}')
        out.header.stamp = self.get_clock().now().to_msg()
        self.outcome_pub.publish(out)

    # --- limits and run-time parameters ---------------------------------------------------
    def declare_limits(self) -> None:
        def limit(name, default, what, top):
            return int(declare(self, name, default, what, read_only=True,
                               integer_range=(1, top)))
        self.max_trajectories = limit('max_trajectories', 16384,
                                      'Most trajectories per kinematic execute request', 1 << 20)
        self.max_physics = limit('max_physics_trajectories', 16,
                                 'Most trajectories per physics-mode execute request', 4096)
        self.max_image_pixels = limit('max_image_pixels', 1 << 20,
                                      'Most pixels (width x height) of one image', 4096 * 4096)
        self.max_batch_pixels = limit('max_batch_pixels', 1 << 22,
                                      'Most pixels over all images of one reset_scenes', 1 << 28)
        self.max_scenes = limit('max_scenes', 4096, 'Most seeds per reset_scenes', 1 << 20)

        def flag(attr):
            return None, lambda v: setattr(self, attr, bool(v))
        live_parameters(self, {'joint_state_rate': (None, self.set_joint_state_rate),
                               'motion_realtime': (None, self.set_motion_realtime),
                               'check_table': flag('check_table'),
                               'publish_on_reset': flag('publish_on_reset'),
                               'publish_camera_on_motion': flag('publish_camera_on_motion')})

    def set_motion_realtime(self, value: bool) -> None:
        self.motion_realtime = self.player.realtime = bool(value)
        with self.player.cond:
            self.player.cond.notify_all()

    def set_joint_state_rate(self, rate: float) -> None:
        self.destroy_timer(self.joint_timer)
        self.joint_timer = self.create_timer(1.0 / rate if rate > 0 else 1e9,
                                             self.publish_joint_state)

    def check_image_size(self, w: int | None, h: int | None, count: int = 1) -> None:
        """Pixel limits of one image and of a batch, checked before anything is rendered."""
        w, h = w or self.sim.width, h or self.sim.height
        if w * h > self.max_image_pixels:
            raise ValueError(f'a {w}x{h} image has {w * h} pixels; the limit is '
                             f'{self.max_image_pixels} (parameter max_image_pixels)')
        if count * w * h > self.max_batch_pixels:
            raise ValueError(f'{count} images of {w}x{h} are {count * w * h} pixels; the limit '
                             f'is {self.max_batch_pixels} per request (parameter '
                             'max_batch_pixels)')

    def check_batch(self, n: int, mode: str) -> None:
        top, name = ((self.max_physics, 'max_physics_trajectories') if mode == 'physics'
                     else (self.max_trajectories, 'max_trajectories'))
        if n > top:
            raise ValueError(f'{n} trajectories exceed the limit of {top} per {mode} request '
                             f'(parameter {name}); split the batch')

    # --- topics ---------------------------------------------------------------------------
    def publish_joint_state(self, q: np.ndarray | None = None, qdot=None) -> None:
        if q is None and self.player.playing:
            return  # the motion publishes every step itself: no periodic state in between
        self.joint_pub.publish(cv.joint_state_msg(self.player.q if q is None else q, qdot,
                                                  stamp=self.get_clock().now().to_msg()))

    def publish_image(self, img: np.ndarray, w: int, h: int) -> None:
        stamp = self.get_clock().now().to_msg()
        info = self.sim.camera_info(w, h)
        self.image_pub.publish(cv.image_to_msg(img, stamp, info['frame_id']))
        self.info_pub.publish(cv.camera_info_msg(info, stamp))

    # --- services -------------------------------------------------------------------------
    def on_reset(self, req, resp):
        R = ResetScene.Response
        try:
            w, h = (req.image_width or None), (req.image_height or None)
            self.check_image_size(w, h)
            self.stop_motion('reset_scene')
            with self.lock:
                img, (pos, quat), z = self.sim.reset(int(req.seed), w, h)
                self.player.set_q(contracts.HOME_POSE)
        except ValueError as e:
            resp.status, resp.message = R.STATUS_INVALID_REQUEST, str(e)
            return resp
        resp.image = cv.image_to_msg(img, self.get_clock().now().to_msg())
        cv.pose_msg(pos, quat, resp.object_pose)
        resp.task_state = cv.array_to_pose2d(z)
        resp.joint_state = cv.joint_state_msg(self.player.q)
        if req.publish_image or self.publish_on_reset:
            self.publish_image(img, img.shape[1], img.shape[0])
        resp.status = R.STATUS_OK
        return resp

    def on_publish_camera(self, req, resp):
        with self.lock:
            img = self.sim.render()
        self.publish_image(img, img.shape[1], img.shape[0])
        resp.success, resp.message = True, f'published {img.shape[1]}x{img.shape[0]} image'
        return resp

    def on_reset_scenes(self, req, resp):
        R = ResetScenes.Response
        try:
            if len(req.seeds) == 0:
                raise ValueError('no seeds given')
            if len(req.seeds) > self.max_scenes:
                raise ValueError(f'{len(req.seeds)} seeds exceed the limit of {self.max_scenes} '
                                 'per request (parameter max_scenes)')
            w, h = (req.image_width or None), (req.image_height or None)
            if req.render:
                self.check_image_size(w, h, len(req.seeds))
            self.stop_motion('reset_scenes')
            with self.lock:
                images, z = self.sim.reset_batch([int(s) for s in req.seeds], req.render, w, h)
        except ValueError as e:
            resp.status, resp.message = R.STATUS_INVALID_REQUEST, str(e)
            return resp
        if images is not None:
            resp.image_height, resp.image_width = int(images.shape[1]), int(images.shape[2])
            resp.images = images.tobytes()
        resp.task_states = cv.to_float64_list(z)
        resp.status = R.STATUS_OK
        return resp

    def on_execute(self, req, resp):
        R = ExecuteTrajectories.Response
        try:
            n = int(req.num_trajectories)
            mode = req.mode or self.mode
            if mode not in MODES:
                raise ValueError(f'unknown mode {mode!r}; expected one of {MODES}')
            self.check_batch(n, mode)
            traj = cv.trajectories_from_flat(req.trajectories, n, req.num_joints, req.num_steps)
            z = None
            if len(req.task_states):
                z = cv.from_float_field(req.task_states, np.float64)
                if z.size != 3 * n:
                    raise ValueError(f'task_states must hold {n} x 3 values, got {z.size}')
                z = z.reshape(n, 3)
                for row in z:  # the patch reset_scene draws from (task.check_task_state)
                    task.check_task_state(row)
            if req.as_motion and n != 1:
                raise ValueError(f'as_motion executes one trajectory; got {n}')
            with self.lock:
                res = self.sim.execute(traj, z, mode=mode, check_table=self.check_table)
                path = self.sim.joint_path(traj[0]) if req.as_motion else None
        except ValueError as e:
            resp.status, resp.message = R.STATUS_INVALID_REQUEST, str(e)
            self.get_logger().warning(f'execute_trajectories rejected: {e}')
            return resp
        resp.message = ''
        if path is not None:
            m = Motion(path, traj[0], time.monotonic())
            self.player.play(m, 'an execute_trajectories motion')
            m.done.wait(60.0)
            if m.how != COMPLETED:
                resp.message = (f'motion {m.how} by {m.reason} after {m.executed} of '
                                f'{contracts.NUM_STEPS} steps (results: the whole trajectory)')
        resp.end_states = cv.to_float64_list(res.end_states)
        resp.rewards = cv.to_float64_list(res.rewards)
        resp.success = [bool(s) for s in res.success]
        resp.item_status = np.asarray(res.item_status, np.uint8).tobytes()
        resp.status = R.STATUS_OK
        return resp

    def close(self) -> None:
        self.unload()
        self.player.close()


def main(args=None) -> None:
    run_managed_node(YumiSimNode, args=args)


if __name__ == '__main__':
    main()
