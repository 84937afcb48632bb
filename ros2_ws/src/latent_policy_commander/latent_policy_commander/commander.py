"""The graph's tasks, the way nav2_simple_commander's ``BasicNavigator`` offers ``goToPose()``:
one :class:`Commander` owns the action and service clients and the subscriptions of a
:class:`~latent_policy_commander.graph.Graph`, builds the goals and requests, and answers in plain
Python (dicts, floats, :class:`GoalFailed`).  Its callers (the campaign's jobs,
latent_campaign.jobs; the deploy command, latent_deploy.deploy) never build a goal or touch rclpy.

- :meth:`Commander.wait_until_ready`   until a task's server is up (a node that exits ends it)
- :meth:`Commander.lifecycle_up` / :meth:`~Commander.lifecycle_down`   the graph's managed nodes
  through its ``lifecycle_manager`` (latent_policy_lifecycle: configure + activate in order;
  deactivate + cleanup + shutdown in reverse)
- :meth:`Commander.select_model`   SelectModel on the ``trajectory_generator`` node
- :meth:`Commander.evaluate`       EvaluateModel on the ``evaluator`` node (Section 4)
- :meth:`Commander.train_policy`   TrainPolicy on the ``em_trainer`` node (Algorithm 1)
- :meth:`Commander.pick`           PickObject on the ``visuomotor_policy`` node
- :meth:`Commander.showcase`       one episode replayed as a motion on ``yumi_sim``
- :meth:`Commander.recorder_started` / :meth:`~Commander.wait_for_recorder` /
  :meth:`~Commander.flush_recorder` / :meth:`~Commander.stop_recording`   the graph's
  ``bag_recorder``
"""
from __future__ import annotations

import json
from pathlib import Path
import threading
import time
from typing import Any, Callable, Iterable, Mapping

import numpy as np
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from evaluator.ros_conversions import settings_to_goal
from evaluator.settings import EvaluationSettings
from latent_policy_commander.graph import Graph
from latent_policy_commander.processes import Interrupted
from latent_policy_common import contracts
from latent_policy_common import graph_contract as gc
from latent_policy_common.conversions import to_float64_list
from latent_policy_common.node_runtime import (
    GoalRejectedError,
    PeerUnavailableError,
    qos_profile,
    run_goal,
)
from latent_policy_lifecycle.manager_client import LifecycleError, LifecycleManagerClient
from latent_policy_msgs.action import EvaluateModel, PickObject, TrainPolicy
from latent_policy_msgs.msg import Episode
from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene, SelectModel

Feedback = Callable[[dict], None]

# The task names of :meth:`Commander.wait_until_ready` and :attr:`GoalFailed.task`.
EVALUATE, TRAIN_POLICY, SHOWCASE, PICK, SELECT_MODEL, LIFECYCLE = (
    'evaluate', 'train_policy', 'showcase', 'pick', 'select_model', 'lifecycle')
LIFECYCLE_REFUSED = -1  # GoalFailed.status of a refused transition (the manager's answer has
                        # no status: success or not, and the node that refused)
RECORDER = 'bag_recorder'  # the recorder node's name in the graph


class GoalFailed(RuntimeError):
    """A goal or request the node answered with a status other than OK: ``status`` (the
    interface's STATUS_* value), ``message`` (the node's reason), ``task`` (what was asked:
    'evaluate', 'train_policy', 'reset', 'motion', 'lifecycle'); ``node``: the node that refused
    a lifecycle transition ('' otherwise)."""

    def __init__(self, task: str, status: int, message: str, node: str = ''):
        super().__init__(f'{task} failed with status {status}: {message}')
        self.task, self.status, self.message, self.node = task, int(status), message, node


class Commander:
    """Tasks on a :class:`~latent_policy_commander.graph.Graph` whose nodes are up (or coming
    up): wait for a task's server with :meth:`wait_until_ready`, then call the task."""

    def __init__(self, graph: Graph, grace: float = 5.0):
        self.graph = graph
        self.grace = grace  # on a stop, how long the recorder may take to catch up
        self._clients: dict[str, Any] = {}
        self._recording = False
        self.bag: Path | None = None  # the recorder's bag (recorder_started)
        self._recorder_topics: tuple[str, ...] = ()
        self._motion_lock = threading.Lock()
        self._motion: list[np.ndarray] = []
        self._motion_sub: Any = None  # joint_states (watch_motion)

    # --- clients -------------------------------------------------------------------------
    def _client(self, name: str):
        """The client of the service or action ``name`` of the graph contract (relative to
        the graph's namespace; LIFECYCLE: the graph's lifecycle_manager), made once."""
        if name not in self._clients:
            g = self.graph
            actions = {gc.EVALUATE_MODEL: EvaluateModel, gc.TRAIN_POLICY: TrainPolicy,
                       gc.PICK: PickObject}  # rclpy#1123-safe clients (Graph.action_client)
            services = {gc.RESET_SCENE: ResetScene, gc.EXECUTE_TRAJECTORIES: ExecuteTrajectories,
                        gc.SELECT_MODEL: SelectModel}
            if name in actions:
                self._clients[name] = g.action_client(actions[name], name)
            elif name in services:
                self._clients[name] = g.node.create_client(services[name], name)
            else:
                self._clients[name] = LifecycleManagerClient(g.node, {
                    LIFECYCLE: gc.LIFECYCLE_MANAGER}[name])
        return self._clients[name]

    def wait_until_ready(self, task: str, timeout: float = 120.0) -> None:
        """Until the server of ``task`` (EVALUATE, TRAIN_POLICY, SHOWCASE, PICK, SELECT_MODEL,
        LIFECYCLE: the lifecycle_manager's services) is up; a node of the graph that exits or a
        stop request ends the wait (``Graph.check_alive``)."""
        if task == LIFECYCLE:
            self._client(LIFECYCLE).wait_for_manager(timeout, poll=self.graph.check_alive)
        elif task in (SHOWCASE, SELECT_MODEL):
            self.graph.wait_for_service(
                self._client({SHOWCASE: gc.RESET_SCENE, SELECT_MODEL: gc.SELECT_MODEL}[task]),
                timeout)
        else:
            self.graph.wait_for_action(self._client(
                {EVALUATE: gc.EVALUATE_MODEL, TRAIN_POLICY: gc.TRAIN_POLICY, PICK: gc.PICK}[task]),
                timeout)

    # --- lifecycle -----------------------------------------------------------------------
    def _lifecycle(self, command: str, timeout: float,
                   on_transition: Callable[[str], None] | None) -> list[str]:
        """One command ('startup', 'shutdown') to the graph's lifecycle_manager once its services
        are up: the transitions it made (``on_transition(line)`` for each, those made before a
        refusal too).  A refusal is :class:`GoalFailed` (task LIFECYCLE, ``node``: who
        refused)."""
        client = self._client(LIFECYCLE)
        poll = self.graph.check_alive  # a node that exits or a stop request ends the wait
        client.wait_for_manager(timeout, poll=poll)
        try:
            lines = getattr(client, command)(timeout=timeout, poll=poll).transitions
        except LifecycleError as e:
            for line in e.outcome.transitions:
                if on_transition is not None:
                    on_transition(line)
            raise GoalFailed(LIFECYCLE, LIFECYCLE_REFUSED, str(e), e.outcome.failed_node) from e
        for line in lines:
            if on_transition is not None:
                on_transition(line)
        return lines

    def lifecycle_up(self, timeout: float = 300.0,
                     on_transition: Callable[[str], None] | None = None) -> list[str]:
        """Configure, then activate, the graph's managed nodes in its order (its
        ``lifecycle_manager``'s STARTUP); the transitions made ('<node>: <state> --<label>-->
        <state>').  Raises :class:`GoalFailed` (task LIFECYCLE) naming the node that refused."""
        return self._lifecycle('startup', timeout, on_transition)

    def lifecycle_down(self, timeout: float = 60.0,
                       on_transition: Callable[[str], None] | None = None) -> list[str]:
        """Deactivate, clean up and shut down the managed nodes in reverse order (the manager's
        SHUTDOWN); the transitions made (GoalFailed as :meth:`lifecycle_up`)."""
        return self._lifecycle('shutdown', timeout, on_transition)

    # --- tasks ---------------------------------------------------------------------------
    def select_model(self, model_id: str) -> dict:
        """Make the graph's ``trajectory_generator`` serve ``model_id`` (a registry id or a
        checkpoint folder); the model it serves now: ``{'model_id', 'family', 'latent_dim',
        'prior', 'checkpoint'}``.  Raises :class:`GoalFailed` when it refuses."""
        r = self.graph.call(self._client(gc.SELECT_MODEL), SelectModel.Request(model_id=model_id))
        if r.status != SelectModel.Response.STATUS_OK:
            raise GoalFailed(SELECT_MODEL, r.status, r.message)
        i = r.info
        return {'model_id': i.model_id, 'family': i.family, 'latent_dim': int(i.latent_dim),
                'prior': i.prior, 'checkpoint': i.checkpoint}

    def evaluate(self, model_id: str, dataset_path: str, output_dir: str,
                 settings: EvaluationSettings, on_feedback: Feedback | None = None) -> dict:
        """Score the model ``model_id`` (served by the graph's trajectory_generator) with
        ``settings``; the evaluator writes ``<output_dir>/<model>.json``.
        ``on_feedback({'stage', 'progress'})`` as the evaluator reports; returns
        ``{'result_path', 'samples_published'}`` (the EvaluationSamples messages the evaluator
        published: one per sample record, the sum of its result's ``record_counts``).  Raises
        :class:`GoalFailed` when the evaluator fails."""
        goal = settings_to_goal(settings, model_id=model_id, dataset_path=dataset_path,
                                output_dir=output_dir)
        res = self.graph.run_action(self._client(gc.EVALUATE_MODEL), goal, feedback=(
            (lambda f: on_feedback({'stage': f.stage, 'progress': float(f.progress)}))
            if on_feedback else None))
        if res.status != EvaluateModel.Result.STATUS_OK:
            raise GoalFailed(EVALUATE, res.status, res.message)
        counts = json.loads(res.metrics.result_json)['metadata']['record_counts']
        return {'result_path': res.result_path, 'samples_published': sum(counts.values())}

    def train_policy(self, method: str, model_id: str, seed: int, iterations: int,
                     batch_size: int, reward_target: float, output_dir: str, em_config: str = '',
                     on_feedback: Feedback | None = None,
                     on_episode: Callable[[dict], None] | None = None) -> dict:
        """One EM policy run (Algorithm 1) of ``method`` ('latent': over the latent actions of
        the model ``model_id``; else the trajectory-space baseline, which takes no model) into
        ``output_dir`` (resumed when it holds a run's checkpoints).

        ``on_feedback({'iteration', 'episodes', 'mean_reward'})`` per iteration;
        ``on_episode({'iteration', 'index', 'reward', 'scene_seed', 'run_id', 'trajectory',
        'task_state'})`` per episode the trainer publishes (from the graph's executor threads,
        one at a time).  Returns the result: ``max_average_reward``, ``mean_rewards``,
        ``success_rates``, ``episodes`` (cumulative, per iteration), ``episodes_to_target``,
        and ``episodes_seen``, the episodes this client received, every one of the last
        iteration's included (waited for up to 30 s: the result can overtake them).

        On a stop (Interrupted) while recording, the recorder is first given up to ``grace`` s
        to take every episode seen so far, so the bag keeps all that this attempt published.
        Raises :class:`GoalFailed` when the trainer fails."""
        g = self.graph
        lock = threading.Lock()
        seen: dict[int, set[int]] = {}  # iteration -> episode indices received

        def episode(ep) -> None:
            with lock:
                seen.setdefault(int(ep.iteration), set()).add(int(ep.index))
                if on_episode is not None:
                    on_episode({'iteration': int(ep.iteration), 'index': int(ep.index),
                                'reward': float(ep.reward), 'scene_seed': int(ep.scene_seed),
                                'run_id': ep.run_id,
                                'trajectory': [float(x) for x in ep.trajectory.data],
                                'task_state': [ep.task_state.x, ep.task_state.y,
                                               ep.task_state.theta]})

        def count() -> int:
            with lock:
                return sum(len(v) for v in seen.values())

        client = self._client(gc.TRAIN_POLICY)
        sub = g.node.create_subscription(Episode, gc.EPISODES.name, episode,
                                         qos_profile(gc.EPISODES))
        try:
            goal = TrainPolicy.Goal(method=method,
                                    model_id=model_id if method == 'latent' else '',
                                    seed=seed, iterations=iterations, batch_size=batch_size,
                                    reward_target=reward_target, output_dir=output_dir,
                                    em_config=em_config)
            try:
                res = g.run_action(client, goal, feedback=(
                    (lambda f: on_feedback({'iteration': int(f.iteration),
                                            'episodes': int(f.episodes),
                                            'mean_reward': float(f.mean_reward)}))
                    if on_feedback else None))
            except Interrupted:
                if self._recording:  # the bag keeps every episode this attempt published
                    self.flush_recorder(gc.EPISODES.name, count(), self.grace)
                raise
            if res.status != TrainPolicy.Result.STATUS_OK:
                raise GoalFailed(TRAIN_POLICY, res.status, res.message)
            episodes = [int(e) for e in res.episodes]
            # The result can come before the last iteration's episodes reached the subscribers.
            last = len(episodes) - 1
            size = episodes[-1] - (episodes[-2] if last else 0)
            end = time.monotonic() + 30.0
            while time.monotonic() < end:
                with lock:
                    if len(seen.get(last, ())) >= size:
                        break
                g.check_alive()
                time.sleep(0.1)
            return {'max_average_reward': res.max_average_reward,
                    'mean_rewards': list(res.mean_rewards),
                    'success_rates': list(res.success_rates),
                    'episodes': episodes,
                    'episodes_to_target': int(res.episodes_to_target),
                    'episodes_seen': count()}
        finally:
            g.node.destroy_subscription(sub)

    def showcase(self, scene_seed: int, trajectory: list[float], task_state: list[float]
                 ) -> float:
        """Reset the scene of ``scene_seed`` (publishing its 640 x 480 camera image), then
        execute ``trajectory`` (NUM_JOINTS x NUM_STEPS) as a motion, a joint state per step;
        the terminal reward.  Raises :class:`GoalFailed` ('reset' or 'motion')."""
        g = self.graph
        r = g.call(self._client(gc.RESET_SCENE), ResetScene.Request(
            seed=scene_seed, publish_image=True, image_width=640, image_height=480))
        if r.status != 0:
            raise GoalFailed('reset', r.status, r.message)
        e = g.call(self._client(gc.EXECUTE_TRAJECTORIES), ExecuteTrajectories.Request(
            num_trajectories=1, num_joints=contracts.NUM_JOINTS, num_steps=contracts.NUM_STEPS,
            trajectories=trajectory, task_states=to_float64_list(np.asarray(task_state)),
            as_motion=True), timeout=60.0, resend_after=None)  # a motion plays once
        if e.status != 0:
            raise GoalFailed('motion', e.status, e.message)
        return float(e.rewards[0])

    def pick(self, seed: int, sample: bool, sample_seed: int, timeout: float):
        """One pick by the graph's ``visuomotor_policy`` after resetting the scene of ``seed``
        (``sample``: a sample of pi(alpha|s) drawn with ``sample_seed`` instead of the mean):
        the PickObject result (its status says how the pick ended), or None when the policy
        node gave none within ``timeout`` + 15 s (it died or hung)."""
        goal = PickObject.Goal(source=PickObject.Goal.SOURCE_RESET_SCENE, seed=int(seed),
                               sample=sample, sample_seed=int(sample_seed),
                               timeout=float(timeout))
        try:  # a goal or result response lost to discovery is recovered (run_goal)
            return run_goal(self._client(gc.PICK), goal, timeout + 15.0, accept_timeout=30.0)
        except (GoalRejectedError, PeerUnavailableError, TimeoutError):
            return None

    def watch_motion(self) -> None:
        """Subscribe to ``joint_states`` and keep every motion step (a state with velocities;
        the simulator's idle timer publishes positions only) for :meth:`take_motion`.  Call it
        while the graph comes up, so the subscription has matched before the first motion."""

        def on_joint_state(msg) -> None:
            if len(msg.velocity):
                with self._motion_lock:
                    self._motion.append(np.array(msg.position))

        if self._motion_sub is None:
            self._motion_sub = self.graph.node.create_subscription(
                JointState, gc.JOINT_STATES.name, on_joint_state, qos_profile(gc.JOINT_STATES))

    def take_motion(self) -> np.ndarray:
        """The joint positions of the motion steps received since the last call, (k, 7)."""
        with self._motion_lock:
            out, self._motion = self._motion, []
        return np.array(out)

    # --- the bag recorder ----------------------------------------------------------------
    def recorder_started(self, bag: Path, topics: Iterable[str]) -> None:
        """The graph's ``bag_recorder`` (started with the other nodes, it discovers their
        topics while they come up) records ``topics`` into ``bag``: :meth:`wait_for_recorder`
        waits for its subscriptions, :meth:`stop_recording` stops it."""
        self.bag, self._recorder_topics = bag, tuple(topics)
        self._recording = True

    def wait_for_recorder(self, timeout: float = 60.0) -> None:
        """Until the recorder subscribed to each of its topics that has a publisher
        (TimeoutError after ``timeout`` s): call it once the publishers are up (after
        :meth:`wait_until_ready`), so that no message is published before it records."""
        g = self.graph
        names = [g.node.resolve_topic_name(t) for t in self._recorder_topics]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            g.check_alive()
            missing = [t for t in names if g.node.get_publishers_info_by_topic(t) and not any(
                i.node_name == RECORDER
                for i in g.node.get_subscriptions_info_by_topic(t))]
            if not missing:
                time.sleep(0.3)  # matching completes shortly after discovery
                return
            time.sleep(0.1)
        raise TimeoutError(f'the bag recorder did not subscribe to {missing} within '
                           f'{timeout:.0f} s')

    def flush_recorder(self, topic: str, count: int, timeout: float) -> None:
        """Give the recorder up to ``timeout`` s to take the ``count`` messages of ``topic``
        the caller saw, before the graph's SIGINT (on a stop, or before closing the graph; no
        stop checks: the stop is under way; a recorder that does not answer is given up on
        quietly)."""
        g = self.graph
        client = g.node.create_client(Trigger, gc.private(RECORDER, gc.RECORDER_FLUSH))
        end = time.monotonic() + timeout
        try:
            if client.wait_for_service(timeout_sec=timeout):
                _wait_recorded(g, client, topic, count, end)
        except (TimeoutError, RuntimeError):
            pass
        finally:
            g.node.destroy_client(client)

    def stop_recording(self, counts: Mapping[str, int] | None = None,
                       timeout: float = 30.0) -> None:
        """Stop the recorder once it holds ``counts[topic]`` messages of each topic (what this
        client saw published): a recorder busy writing camera images or large sample records
        lags its publishers, and a SIGINT would drop what it has not taken yet.  Without
        ``counts``: after 0.5 s."""
        g = self.graph
        time.sleep(0.5)
        if counts:
            client = g.node.create_client(Trigger, gc.private(RECORDER, gc.RECORDER_FLUSH))
            try:
                g.wait_for_service(client, 30.0)
                end = time.monotonic() + timeout
                for topic, count in counts.items():
                    _wait_recorded(g, client, topic, count, end)
            finally:
                g.node.destroy_client(client)
        g.stop(RECORDER)
        self._recording = False

def _wait_recorded(g: Graph, client, topic: str, count: int, end: float) -> None:
    """Ask the recorder (its flush service, ``client``) until it holds ``count`` messages of
    ``topic`` or the monotonic time ``end`` passes."""
    name = g.node.resolve_topic_name(topic)
    while time.monotonic() < end:
        msg = g.call(client, Trigger.Request(), timeout=max(0.5, end - time.monotonic()))
        if _recorded(msg.message, name) >= count:
            return
        time.sleep(0.2)


def _recorded(flush_message: str, topic: str) -> int:
    """The messages of ``topic`` the recorder holds, from its flush answer
    ('...; /ns/topic=N /ns/other=M')."""
    got = dict(kv.split('=', 1) for kv in flush_message.partition('; ')[2].split() if '=' in kv)
    return int(got.get(topic, 0))
