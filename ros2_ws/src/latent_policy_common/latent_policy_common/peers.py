"""A node's calls to the other nodes of the graph, as numpy in and numpy out.

- ``GeneratorPeer``: the trajectory_generator's ``select_model`` and ``generate_trajectories``
  (tau = g(alpha), paper Section 5.1);
- ``SimulatorPeer``: yumi_sim's ``reset_scenes``, ``reset_scene`` and ``execute_trajectories``.

Each service is called through a ``node_runtime.ServiceCaller`` (a blocking call with a timeout
that re-sends the idempotent request).  Two errors come out: ``PeerUnavailableError`` (from
node_runtime: the service is not there or did not answer in time) and ``PeerError`` (the peer
answered with a non-OK status; it names the peer, the service and the peer's reason).
``parameters(names)`` reads the peer node's own parameters (its request limits), so a node can
split its batches to fit them; every batch call takes a ``chunk`` (most items per request).  A
response of the wrong size gives ValueError (``conversions``).  This is node plumbing like
node_runtime: it imports message types and is used by node modules only, never by cores.
"""
from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any, Iterable, Optional

import numpy as np
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.node import NodeNameNonExistentError
from rclpy.parameter import parameter_value_to_python

from latent_policy_common import contracts
from latent_policy_common import conversions as cv
from latent_policy_common import graph_contract as gc
from latent_policy_common.node_runtime import PeerUnavailableError, ServiceCaller
from latent_policy_msgs.srv import (
    ExecuteTrajectories,
    GenerateTrajectories,
    ResetScene,
    ResetScenes,
    SelectModel,
)

__all__ = ['GeneratorPeer', 'PeerError', 'PeerUnavailableError', 'SceneReset', 'Executed',
           'SimulatorPeer']


class PeerError(RuntimeError):
    """A peer answered with a non-OK status: ``peer``, ``service`` (resolved name), ``status``
    and ``reason`` (the peer's message)."""

    def __init__(self, peer: str, service: str, status: int, reason: str):
        super().__init__(f'{peer} refused {service}: {reason}')
        self.peer, self.service, self.status, self.reason = peer, service, int(status), reason


class _Peer:
    """The ServiceCallers of one peer node, one per service this node calls (only those named
    in ``calls``, so a node has no client it does not use)."""

    name = ''
    SERVICES: dict[str, Any] = {}

    def __init__(self, node, timeout: float, calls: Iterable[str] | None = None):
        names = tuple(self.SERVICES) if calls is None else tuple(calls)
        unknown = sorted(set(names) - set(self.SERVICES))
        if unknown:
            raise ValueError(f'{self.name} serves {sorted(self.SERVICES)}, not {unknown}')
        self.node = node
        self._timeout = float(timeout)
        self.callers = {n: ServiceCaller(node, self.SERVICES[n], n, self._timeout)
                        for n in names}
        self._parameter_callers: dict[str, ServiceCaller] = {}
        # The names errors give: with the node's namespace (remappings applied).
        self.service_names = {n: node.resolve_service_name(n) for n in names}

    @property
    def timeout(self) -> float:
        """Seconds a call waits for its answer unless it names its own (a node's live
        ``peer_timeout`` sets it)."""
        return self._timeout

    @timeout.setter
    def timeout(self, seconds: float) -> None:
        self._timeout = float(seconds)
        for caller in self.callers.values():
            caller.timeout = self._timeout

    def parameters(self, names: Iterable[str], timeout: float | None = None) -> dict[str, Any]:
        """Values of the named parameters of the node that serves this peer's services (a
        name the node does not declare is left out): how a node learns its peer's request
        limits at a goal.  PeerUnavailableError when no node serves them or its
        get_parameters does not answer."""
        names = list(names)
        service, caller = next(iter(self.callers.items()))
        caller.wait(timeout)
        # The service's endpoint can be discovered before the graph lists which node it
        # belongs to (DDS announces them separately; seconds apart on a loaded machine), so
        # look again until the timeout before calling the peer absent.
        deadline = time.monotonic() + (self._timeout if timeout is None else float(timeout))
        while (found := serving_node(self.node, self.service_names[service])) is None:
            if time.monotonic() >= deadline:
                raise PeerUnavailableError(f'no node serves {self.service_names[service]}')
            time.sleep(0.05)
        path = f'{found[1].rstrip("/")}/{found[0]}/get_parameters'
        if path not in self._parameter_callers:
            self._parameter_callers[path] = ServiceCaller(self.node, GetParameters, path,
                                                          self._timeout)
        resp = self._parameter_callers[path](GetParameters.Request(names=names), timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, resp.values)
                if v.type != ParameterType.PARAMETER_NOT_SET}

    def _call(self, service: str, request, timeout: float | None):
        caller = self.callers.get(service)
        if caller is None:
            raise RuntimeError(f'this {type(self).__name__} was made without {service} '
                               f'(calls={sorted(self.callers)})')
        resp = caller(request, timeout=timeout)
        if resp.status != resp.STATUS_OK:
            raise PeerError(self.name, self.service_names[service], resp.status, resp.message)
        return resp


def serving_node(node, service: str) -> tuple[str, str] | None:
    """(name, namespace) of the node that serves the resolved ``service``, None if none."""
    for name, namespace in node.get_node_names_and_namespaces():
        try:
            served = node.get_service_names_and_types_by_node(name, namespace)
        except NodeNameNonExistentError:  # left the graph meanwhile
            continue
        if any(s == service for s, _types in served):
            return name, namespace
    return None


def _chunks(n: int, chunk: int | None) -> list[slice]:
    """Request-sized slices of n items: one request when ``chunk`` is None (or n is 0, so an
    empty batch gets the peer's own refusal)."""
    if chunk is None or n == 0:
        return [slice(0, n)]
    if chunk < 1:
        raise ValueError(f'chunk must be >= 1 item per request, got {chunk}')
    return [slice(i, i + int(chunk)) for i in range(0, n, int(chunk))]


class GeneratorPeer(_Peer):
    """The trajectory_generator node: model selection and batched latent -> trajectory."""

    name = 'trajectory_generator'
    SERVICES = {gc.SELECT_MODEL: SelectModel, gc.GENERATE_TRAJECTORIES: GenerateTrajectories}

    def select(self, model_id: str, timeout: float | None = None):
        """Switch the served model; its latent_policy_msgs/ModelInfo (model_id, family,
        latent_dim N_alpha, prior)."""
        return self._call(gc.SELECT_MODEL, SelectModel.Request(model_id=model_id), timeout).info

    def generate(self, latents: np.ndarray, model_id: str = '', chunk: int | None = None,
                 timeout: float | None = None) -> np.ndarray:
        """Latent actions alpha (n, N_alpha) -> trajectories tau = g(alpha), (n, 7, 79) float32;
        ``model_id`` '' is the model being served; ``chunk``: most latents per request."""
        z = np.ascontiguousarray(latents, np.float32)
        out = []
        for part in _chunks(len(z), chunk):
            c = z[part]
            resp = self._call(gc.GENERATE_TRAJECTORIES, GenerateTrajectories.Request(
                model_id=model_id, num_latents=c.shape[0], latent_dim=c.shape[1],
                latents=cv.to_float32_list(c)), timeout)
            out.append(cv.trajectories_from_flat(resp.trajectories, resp.num_trajectories,
                                                 resp.num_joints, resp.num_steps))
        return np.concatenate(out)


@dataclass(frozen=True)
class SceneReset:
    """One reset scene (``reset_scene``): the observation s, the stamp it was published with,
    the task state z (x, y, yaw) and the object's pose (position, quaternion x, y, z, w)."""
    image: np.ndarray
    stamp: Any
    task_state: np.ndarray
    object_pose: tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Executed:
    """A batch's outcome: end states (n, 6) x, y, z, roll, pitch, yaw, terminal rewards (n,)
    in [0, 1] and success (n,) bool."""
    end_states: np.ndarray
    rewards: np.ndarray
    success: np.ndarray


class SimulatorPeer(_Peer):
    """The yumi_sim node: seeded scene resets and batched trajectory execution."""

    name = 'yumi_sim'
    SERVICES = {gc.RESET_SCENES: ResetScenes, gc.RESET_SCENE: ResetScene,
                gc.EXECUTE_TRAJECTORIES: ExecuteTrajectories}

    def reset_scenes(self, seeds, render: bool, width: int = 0, height: int = 0,
                     timeout: float | None = None, chunk: int | None = None
                     ) -> tuple[Optional[np.ndarray], np.ndarray]:
        """One scene per seed: (images (n, H, W, 3) uint8 or None unless ``render``, task
        states z (n, 3) float64); width / height 0 are the simulator's own; ``chunk``: most
        seeds per request."""
        all_seeds = [int(s) for s in np.asarray(seeds).reshape(-1)]
        images, states = [], []
        for part in _chunks(len(all_seeds), chunk):
            req = ResetScenes.Request(seeds=all_seeds[part], render=bool(render),
                                      image_width=int(width), image_height=int(height))
            resp = self._call(gc.RESET_SCENES, req, timeout)
            n = len(req.seeds)
            states.append(cv.from_float_field(resp.task_states, np.float64).reshape(
                n, len(contracts.TASK_STATE_FIELDS)))
            if render:
                images.append(cv.images_from_flat(resp.images, n, resp.image_height,
                                                  resp.image_width))
        return (np.concatenate(images) if render else None), np.concatenate(states)

    def reset_scene(self, seed: int, publish_image: bool = False, width: int = 0,
                    height: int = 0, timeout: float | None = None) -> SceneReset:
        """Reset the scene from ``seed`` (also publishing its camera image when
        ``publish_image``)."""
        resp = self._call(gc.RESET_SCENE, ResetScene.Request(
            seed=int(seed), publish_image=bool(publish_image), image_width=int(width),
            image_height=int(height)), timeout)
        return SceneReset(image=cv.msg_to_image(resp.image), stamp=resp.image.header.stamp,
                          task_state=cv.pose2d_to_array(resp.task_state),
                          object_pose=cv.pose_to_arrays(resp.object_pose))

    def execute(self, trajectories: np.ndarray, task_states: np.ndarray | None = None,
                chunk: int | None = None, timeout: float | None = None) -> Executed:
        """Run trajectories (n, 7, 79) from the home pose, in scenes with objects at
        ``task_states`` (n, 3) (None: the current scene); ``chunk``: most per request."""
        t = np.ascontiguousarray(trajectories, np.float32)
        z = None if task_states is None else np.asarray(task_states, np.float64)
        end_states, rewards, success = [], [], []
        for part in _chunks(len(t), chunk):
            c = t[part]
            req = ExecuteTrajectories.Request(
                num_trajectories=len(c), num_joints=contracts.NUM_JOINTS,
                num_steps=contracts.NUM_STEPS, trajectories=cv.to_float32_list(c))
            if z is not None:
                req.task_states = cv.to_float64_list(z[part])
            resp = self._call(gc.EXECUTE_TRAJECTORIES, req, timeout)
            end_states.append(cv.from_float_field(resp.end_states, np.float64).reshape(
                len(c), contracts.END_STATE_DIM))
            rewards.append(cv.from_float_field(resp.rewards, np.float64))
            success.append(np.asarray(resp.success, dtype=bool))
        return Executed(np.concatenate(end_states), np.concatenate(rewards),
                        np.concatenate(success))
