"""trajectory_generator node: serves a generative model g (beta-VAE / InfoGAN) on the graph.

Services (relative names):
  generate_trajectories  latent_policy_msgs/GenerateTrajectories: latents [N, Na] -> (N, 7, 79)
  select_model           latent_policy_msgs/SelectModel: switch the served model (an id of the
                         models_dir registry, or a model folder); loaded models are cached
Topics:
  latent_action  (sub)   std_msgs/Float32MultiArray, one latent alpha
  trajectory     (pub)   trajectory_msgs/JointTrajectory: g(alpha) as velocities, 0.1 s steps
  model_info     (pub)   latent_policy_msgs/ModelInfo, latched (reliable, transient local)
Wrong latent size, NaN/inf, an empty batch or an unknown model get an error status and the
reason; the node keeps serving.
Managed node (latent_policy_common.managed): configure loads the start-up model, cleanup frees
the loaded models; services and topics work while active; ``autostart`` (default true)
configures and activates at start-up; diagnostics on /diagnostics at 1 Hz.
"""
from __future__ import annotations

import json
import threading

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float32MultiArray
from trajectory_msgs.msg import JointTrajectory

from generative_models.registry import CheckpointError, list_models, load_model, resolve_model_dir
from latent_policy_common import conversions as cv
from latent_policy_common.managed import ManagedNode, run_managed_node
from latent_policy_common.node_runtime import declare, guarded
from latent_policy_msgs.msg import ModelInfo
from latent_policy_msgs.srv import GenerateTrajectories, SelectModel

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def model_info(model, folder) -> ModelInfo:
    return ModelInfo(model_id=model.model_id, family=model.family,
                     latent_dim=int(model.latent_dim), prior=model.prior,
                     checkpoint=str(folder), spec_json=json.dumps(model.spec, default=str))


class TrajectoryGeneratorNode(ManagedNode):

    task = 'trajectory generation'

    def __init__(self):
        super().__init__('trajectory_generator')
        self.models_dir = declare(self, 'models_dir', 'runs/quick/models',
                                  'Registry folder holding models/<id>/', read_only=True)
        self.initial = declare(self, 'model', '', 'Model served at start-up (id or folder)',
                               read_only=True)
        self.device = declare(self, 'device', 'cpu', 'Torch device: cpu | cuda | auto',
                              read_only=True)
        threads = int(declare(self, 'threads', 1, 'Torch CPU threads', read_only=True))
        import torch
        torch.set_num_threads(max(1, threads))
        self.lock = threading.Lock()
        self.cache: dict[str, object] = {}
        self.folders: dict[str, object] = {}
        self.model = None
        self.info_pub = self.create_publisher(ModelInfo, 'model_info', LATCHED)
        self.traj_pub = self.create_publisher(JointTrajectory, 'trajectory', RELIABLE)
        group = MutuallyExclusiveCallbackGroup()
        self.create_service(GenerateTrajectories, 'generate_trajectories',
                            guarded(self, self.on_generate), callback_group=group)
        self.create_service(SelectModel, 'select_model', guarded(self, self.on_select),
                            callback_group=group)
        self.create_subscription(Float32MultiArray, 'latent_action', self.on_latent, RELIABLE,
                                 callback_group=group)

    # --- lifecycle ------------------------------------------------------------------------
    def load(self) -> None:
        if self.initial:
            self.select(self.initial)  # a bad start-up model fails configure (autostart: exit)
        self.get_logger().info(
            f'trajectory_generator ready: serving {self.model.model_id if self.model else "none"}'
            f' (models_dir {self.models_dir})')

    def activated(self) -> None:
        if self.model is not None:  # model_info published during configure was dropped
            self.info_pub.publish(self.info(self.model))

    def unload(self) -> None:
        with self.lock:
            self.cache.clear()
            self.folders.clear()
            self.model = None

    def diagnostic_values(self) -> dict:
        model = self.model
        return {'model_id': model.model_id if model else '', 'models_dir': self.models_dir,
                'models_cached': len({id(m) for m in self.cache.values()})}

    def select(self, key: str):
        with self.lock:
            model = self.cache.get(key)
            if model is None:
                folder = resolve_model_dir(key, self.models_dir)
                model = load_model(folder, device=self.device)
                self.folders[model.model_id] = folder
                self.cache[key] = self.cache[model.model_id] = model
            changed = self.model is not model
            self.model = model
        if changed:
            self.info_pub.publish(self.info(model))
            self.get_logger().info(f'serving {model.model_id} ({model.family}, '
                                   f'N_alpha={model.latent_dim}, prior {model.prior})')
        return model

    def info(self, model) -> ModelInfo:
        return model_info(model, self.folders.get(model.model_id, ''))

    def on_select(self, req, resp):
        R = SelectModel.Response
        if not req.model_id:
            if self.model is None:
                resp.status, resp.message = R.STATUS_INVALID_REQUEST, 'no model is served yet'
                return resp
            resp.status, resp.info = R.STATUS_OK, self.info(self.model)
            return resp
        try:
            model = self.select(req.model_id)
        except CheckpointError as e:
            resp.status, resp.message = R.STATUS_UNKNOWN_MODEL, str(e)
            return resp
        resp.status, resp.info = R.STATUS_OK, self.info(model)
        return resp

    def on_generate(self, req, resp):
        R = GenerateTrajectories.Response
        model = self.model
        if model is None:
            resp.status, resp.message = R.STATUS_UNKNOWN_MODEL, 'no model is served; call ' \
                                                                'select_model first'
            return resp
        if req.model_id and req.model_id != model.model_id:
            resp.status = R.STATUS_UNKNOWN_MODEL
            resp.message = (f'serving {model.model_id}, not {req.model_id!r}; call '
                            f'select_model first (known: '
                            f'{", ".join(e["model_id"] for e in list_models(self.models_dir))})')
            return resp
        try:
            n, dim = int(req.num_latents), int(req.latent_dim)
            if n == 0:
                raise ValueError('empty latent batch')
            if dim != model.latent_dim:
                raise ValueError(f'{model.model_id} has latent_dim {model.latent_dim}, '
                                 f'request says {dim}')
            z = cv.from_float_field(req.latents, np.float32)
            if z.size != n * dim:
                raise ValueError(f'{z.size} values do not make {n} latents of {dim}')
            with self.lock:
                traj = model.generate(z.reshape(n, dim))
        except ValueError as e:
            resp.status, resp.message = R.STATUS_INVALID_REQUEST, str(e)
            return resp
        resp.model_id = model.model_id
        resp.num_trajectories, (resp.num_joints, resp.num_steps) = n, traj.shape[1:]
        resp.trajectories = cv.to_float32_list(traj)
        resp.status = R.STATUS_OK
        return resp

    def on_latent(self, msg: Float32MultiArray) -> None:
        model = self.model
        if model is None:
            self.get_logger().warning('latent_action ignored: no model is served')
            return
        try:
            z = np.asarray(msg.data, np.float32).reshape(1, -1)
            with self.lock:
                traj = model.generate(z)[0]
        except ValueError as e:
            self.get_logger().warning(f'latent_action rejected: {e}')
            return
        self.traj_pub.publish(cv.trajectory_to_joint_trajectory(
            traj, stamp=self.get_clock().now().to_msg()))


def main(args=None) -> None:
    run_managed_node(TrajectoryGeneratorNode, args=args)


if __name__ == '__main__':
    main()
