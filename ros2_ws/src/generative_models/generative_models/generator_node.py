"""trajectory_generator node: serves a generative model g (beta-VAE / InfoGAN) on the graph.

Services (relative names):
  generate_trajectories  latent_policy_msgs/GenerateTrajectories: latents [N, Na] -> (N, 7, 79)
  select_model           latent_policy_msgs/SelectModel: switch the served model (an id of the
                         models_dir registry, or a model folder inside models_dir); loaded
                         models are cached (LRU, model_cache_size) by resolved folder and the
                         weights' sha256, never by what a spec claims
Topics:
  latent_action  (sub)   std_msgs/Float32MultiArray, one latent alpha
  trajectory     (pub)   trajectory_msgs/JointTrajectory: g(alpha) as velocities, 0.1 s steps
  model_info     (pub)   latent_policy_msgs/ModelInfo, latched (reliable, transient local)
Wrong latent size, NaN/inf, an empty batch or an unknown model get an error status and the
reason; the node keeps serving.  Limits (read-only parameters, answered with
STATUS_INVALID_REQUEST naming the limit): ``max_latents`` per generate request (default 16384,
about 36 MB of trajectories, well under a second on one core); model ids are the names of
``models_dir``'s direct sub-folders: folders outside it or nested deeper in it (``nest/VAE1``
could carry another model's id), a spec whose model_id is not its folder's name, and latents
whose trajectories are not finite are refused.  Requests are served one at a time (one torch
module; a batch at the limit answers within about a second, so select_model waits at most that
long).
Managed node (latent_policy_common.managed): configure loads the start-up model, cleanup frees
the loaded models; services and topics work while active; ``autostart`` (default true)
configures and activates at start-up; diagnostics on /diagnostics at 1 Hz.
"""
from __future__ import annotations

from collections import OrderedDict
import json
import threading

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from std_msgs.msg import Float32MultiArray
import torch
from trajectory_msgs.msg import JointTrajectory

from generative_models.model import TrajectoryModel
from generative_models.registry import (
    CheckpointError,
    ModelPathError,
    confined_model_dir,
    list_models,
    load_model,
    model_fingerprint,
)
from latent_policy_common import conversions as cv
from latent_policy_common import graph_contract as gc
from latent_policy_common.managed import ManagedNode, run_managed_node
from latent_policy_common.node_runtime import declare, guarded, qos_profile
from latent_policy_msgs.msg import ModelInfo
from latent_policy_msgs.srv import GenerateTrajectories, SelectModel


def model_info(model, folder) -> ModelInfo:
    return ModelInfo(model_id=model.model_id, family=model.family,
                     latent_dim=int(model.latent_dim), prior=model.prior,
                     checkpoint=str(folder), spec_json=json.dumps(model.spec, default=str))


def check_finite(traj: np.ndarray) -> None:
    """Outputs are checked as well as inputs: huge finite latents can overflow the network."""
    bad = int(np.count_nonzero(~np.isfinite(traj)))
    if bad:
        raise ValueError(f'these latents give {bad} non-finite trajectory values (latents far '
                         'outside the prior overflow the generator); nothing is returned')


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
        self.cache_size = int(declare(self, 'model_cache_size', 4,
                                      'Loaded models kept (least recently used dropped first)',
                                      read_only=True, integer_range=(1, 64)))
        self.max_latents = int(declare(self, 'max_latents', 16384,
                                       'Most latents in one generate_trajectories request',
                                       read_only=True, integer_range=(1, 1 << 20)))
        torch.set_num_threads(max(1, threads))
        self.lock = threading.Lock()
        # (resolved folder, weights sha256) -> model; bounded LRU, so requests for many
        # models (or one folder rewritten) cannot grow memory without limit
        self.cache: OrderedDict[tuple[str, str], TrajectoryModel] = OrderedDict()
        self.model_folder = ''
        self.model: TrajectoryModel | None = None
        self.info_pub = self.create_publisher(ModelInfo, gc.MODEL_INFO.name,
                                              qos_profile(gc.MODEL_INFO))
        self.traj_pub = self.create_publisher(JointTrajectory, gc.TRAJECTORY.name,
                                              qos_profile(gc.TRAJECTORY))
        group = MutuallyExclusiveCallbackGroup()
        self.create_service(GenerateTrajectories, gc.GENERATE_TRAJECTORIES,
                            guarded(self, self.on_generate), callback_group=group)
        self.create_service(SelectModel, gc.SELECT_MODEL, guarded(self, self.on_select),
                            callback_group=group)
        self.create_subscription(Float32MultiArray, gc.LATENT_ACTION.name, self.on_latent,
                                 qos_profile(gc.LATENT_ACTION), callback_group=group)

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
            self.model = None
            self.model_folder = ''

    def diagnostic_values(self) -> dict:
        model = self.model
        return {'model_id': model.model_id if model else '', 'models_dir': self.models_dir,
                'models_cached': len({id(m) for m in self.cache.values()})}

    def select(self, key: str):
        folder = confined_model_dir(key, self.models_dir)
        with self.lock:
            _, sha = model_fingerprint(folder)
            cache_key = (str(folder), sha)
            model = self.cache.get(cache_key)
            if model is None:
                model = load_model(folder, device=self.device)
                self.cache[cache_key] = model
                while len(self.cache) > self.cache_size:
                    self.cache.popitem(last=False)
            self.cache.move_to_end(cache_key)
            changed = self.model is not model
            self.model = model
            self.model_folder = str(folder)
        if changed:
            self.info_pub.publish(self.info(model))
            self.get_logger().info(f'serving {model.model_id} ({model.family}, '
                                   f'N_alpha={model.latent_dim}, prior {model.prior}) from '
                                   f'{folder}')
        return model

    def info(self, model) -> ModelInfo:
        return model_info(model, self.model_folder)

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
        except ModelPathError as e:
            resp.status, resp.message = R.STATUS_INVALID_REQUEST, str(e)
            return resp
        except (CheckpointError, OSError) as e:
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
            if n > self.max_latents:
                raise ValueError(f'{n} latents exceed the limit of {self.max_latents} per '
                                 'request (parameter max_latents); split the batch')
            if dim != model.latent_dim:
                raise ValueError(f'{model.model_id} has latent_dim {model.latent_dim}, '
                                 f'request says {dim}')
            z = cv.from_float_field(req.latents, np.float32)
            if z.size != n * dim:
                raise ValueError(f'{z.size} values do not make {n} latents of {dim}')
            with self.lock:
                traj = model.generate(z.reshape(n, dim))
            check_finite(traj)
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
            check_finite(traj)
        except ValueError as e:
            self.get_logger().warning(f'latent_action rejected: {e}')
            return
        self.traj_pub.publish(cv.trajectory_to_joint_trajectory(
            traj, stamp=self.get_clock().now().to_msg()))


def main(args=None) -> None:
    run_managed_node(TrajectoryGeneratorNode, args=args)


if __name__ == '__main__':
    main()
