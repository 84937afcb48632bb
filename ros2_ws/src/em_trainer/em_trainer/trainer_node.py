"""em_trainer node: trains one policy per TrainPolicy goal over the graph (Algorithm 1).

The EM core (em_trainer.runs.run_training) talks to the world through an Environment; this node's
:class:`RosEnvironment` implements it with the simulator's ``reset_scenes`` and
``execute_trajectories`` and the generator's ``generate_trajectories`` services, one request per
batch or several within the peers' limits (below).  Every episode is published reliably on
``episodes`` (latent_policy_msgs/Episode), so a bag of a run holds the whole learning curve;
feedback comes once per iteration.

Bad goals get STATUS_INVALID_GOAL and the reason; cancel stops at the next iteration boundary
with the checkpoint on disk (the run resumes from its folder, and the log says where it resumed);
a peer that stops answering gives STATUS_PEER_UNAVAILABLE with the service's name, not a hang.

Checked before any work (docs/design.md "Limits"): ``output_dir`` must lie inside ``results_root``
when that is set (a relative one is taken from it), have no name over 255 bytes and be writable
(a probe file is created and removed); a folder whose ``config.json`` or newest checkpoint does
not load is refused with that file's path; ``reward_target`` must be a
finite number in [0, 1]; ``iterations`` <= ``max_iterations`` (10000) and ``batch_size`` <=
``max_batch_size`` (1024 episodes).  A batch is split into reset/generate/execute requests
within the peers' own limits, read from their parameters at each goal (yumi_sim's
``max_batch_pixels`` / ``max_scenes`` / ``max_trajectories`` / ``max_physics_trajectories``,
the generator's ``max_latents``; 256 scenes of 128 x 128 per reset_scenes by default), so every
batch size up to the limit is served; an observation larger than ``max_batch_pixels`` is
refused at the goal naming it.  The tuned EM's M-step buffer is max(512, batch_size) scenes.
Writable parameters (applied at run time): peer_timeout, publish_images; the others are
read-only.

Managed node (latent_policy_common.managed): configure checks ``results_root`` (a folder that
cannot be written fails it, naming the parameter), activate serves goals, a goal sent while the
node is not active is rejected (the reason is logged and on /diagnostics), a run going when the
node is deactivated runs to its end (its episodes are published only while active);
``autostart`` (default true) configures and activates at start-up, ``autostart:=false`` leaves
that to a lifecycle_manager.
"""
from __future__ import annotations

import math
from pathlib import Path
import time

import torch

from em_trainer.cli import make_config
from em_trainer.runs import RunFolder, run_training
from latent_policy_common import contracts
from latent_policy_common import conversions as cv
from latent_policy_common import graph_contract as gc
from latent_policy_common.managed import ManagedNode, run_managed_node
from latent_policy_common.node_runtime import (
    OneGoalAtATime,
    check_writable_dir,
    confined_path,
    declare,
    finish_goal,
    forward_logging,
    live_parameters,
    qos_profile,
)
from latent_policy_common.peers import (
    GeneratorPeer,
    PeerError,
    PeerUnavailableError,
    SimulatorPeer,
)
from latent_policy_msgs.action import TrainPolicy
from latent_policy_msgs.msg import Episode

# The peers' limit parameters that bound one request (yumi_sim, trajectory_generator).
SIM_LIMITS = ('max_scenes', 'max_batch_pixels', 'image_width', 'image_height',
              'max_trajectories', 'max_physics_trajectories', 'execution_mode')
GENERATOR_LIMITS = ('max_latents',)


def request_chunks(sim: dict, gen: dict) -> dict[str, int | None]:
    """Most items per request of each batch call, from the peers' limit parameters (None: the
    peer does not say, one request per batch): reset_scenes renders at most max_batch_pixels
    and max_scenes, execute_trajectories runs at most max_trajectories (max_physics_trajectories
    in physics mode), generate_trajectories takes at most max_latents.  ValueError naming the
    limit when not even one item fits a request."""
    chunks: dict[str, int | None] = {'reset': sim.get('max_scenes'),
                                     'generate': gen.get('max_latents')}
    if 'max_batch_pixels' in sim and 'image_width' in sim and 'image_height' in sim:
        pixels = int(sim['image_width']) * int(sim['image_height'])
        per_request = int(sim['max_batch_pixels']) // max(1, pixels)
        if per_request < 1:
            raise ValueError(f"one {sim['image_width']}x{sim['image_height']} observation "
                             f"exceeds the simulator's limit of {sim['max_batch_pixels']} "
                             'pixels per reset_scenes (its parameter max_batch_pixels)')
        chunks['reset'] = min(per_request, chunks['reset'] or per_request)
    physics = sim.get('execution_mode') == 'physics'
    chunks['execute'] = sim.get('max_physics_trajectories' if physics else 'max_trajectories')
    return chunks


class RosEnvironment:
    """em_trainer.environment.Environment over the graph's services: a batch is one request
    per service, or several of at most ``chunks[call]`` items each (the peers' limits)."""

    def __init__(self, generator: GeneratorPeer, simulator: SimulatorPeer, model_id: str,
                 chunks: dict[str, int | None] | None = None):
        self.generator, self.simulator, self.model_id = generator, simulator, model_id
        self.chunks = chunks or {}

    def reset(self, seeds, render):
        return self.simulator.reset_scenes(seeds, render, chunk=self.chunks.get('reset'))

    def generate(self, latents):
        return self.generator.generate(latents, model_id=self.model_id,
                                       chunk=self.chunks.get('generate'))

    def execute(self, trajectories, task_states):
        out = self.simulator.execute(trajectories, task_states,
                                     chunk=self.chunks.get('execute'))
        return out.end_states, out.rewards, out.success


def episode_messages(batch, run_id: str, model_id: str, seed: int, stamp, with_images: bool):
    """One Episode message per row of an em_trainer.em.EpisodeBatch."""
    for i in range(len(batch)):
        ep = Episode()
        ep.header.stamp = stamp
        ep.run_id, ep.model_id, ep.seed = run_id, model_id, int(seed)
        ep.iteration, ep.index = int(batch.iteration), int(batch.first_index + i)
        ep.episodes_so_far = int(batch.episodes_before + i + 1)
        ep.scene_seed = int(batch.scene_seeds[i])
        if with_images and batch.images is not None:
            cv.image_to_msg(batch.images[i], stamp, msg=ep.observation)
        ep.task_state = cv.array_to_pose2d(batch.task_states[i])
        ep.latent_action = cv.to_float32_list(batch.latent_actions[i])
        cv.tensor_to_msg(batch.trajectories[i], ep.trajectory)
        ep.end_state = [float(v) for v in batch.end_states[i]]
        ep.reward, ep.success = float(batch.rewards[i]), bool(batch.success[i])
        yield ep


class EMTrainerNode(ManagedNode):

    task = 'policy training'

    def __init__(self):
        super().__init__('em_trainer')
        timeout = float(declare(self, 'peer_timeout', 60.0,
                                'Seconds to wait for the simulator or generator',
                                float_range=(0.1, 3600.0)))
        self.with_images = bool(declare(self, 'publish_images', True,
                                        'Put each observation image into its Episode'))
        self.results_root = declare(self, 'results_root', '',
                                    'Folder every output_dir must lie in ("" = not confined)',
                                    read_only=True)
        self.max_iterations = int(declare(self, 'max_iterations', 10000,
                                          'Most EM iterations per goal', read_only=True,
                                          integer_range=(1, 1 << 31)))
        self.max_batch_size = int(declare(self, 'max_batch_size', 1024,
                                          'Most episodes per iteration', read_only=True,
                                          integer_range=(2, 1 << 20)))
        threads = int(declare(self, 'threads', 1, 'Torch CPU threads', read_only=True))
        # No device parameter: EM trains on the CPU (its networks are small and each iteration
        # waits on the simulator); the GPU paths are the generative models' training and the
        # trajectory_generator node (the campaign gives its --device to those only).
        torch.set_num_threads(max(1, threads))
        self.simulator = SimulatorPeer(self, timeout,
                                       calls=(gc.RESET_SCENES, gc.EXECUTE_TRAJECTORIES))
        self.generator = GeneratorPeer(self, timeout)
        self.episode_pub = self.create_publisher(Episode, gc.EPISODES.name,
                                                 qos_profile(gc.EPISODES))
        self.server = OneGoalAtATime(self, TrainPolicy, gc.TRAIN_POLICY, self.execute,
                                     'a training run')
        live_parameters(self, {
            'peer_timeout': (None, self.set_timeout),
            'publish_images': (None, lambda v: setattr(self, 'with_images', bool(v)))})
        forward_logging(self, 'em_trainer')  # the core's resume line reaches the node log
        self.get_logger().info('em_trainer ready')

    def set_timeout(self, seconds: float) -> None:
        self.simulator.timeout = self.generator.timeout = float(seconds)

    def load(self) -> None:
        """Configure: a ``results_root`` given by parameter must be usable (else configure
        fails with the reason)."""
        if self.results_root:
            check_writable_dir(Path(self.results_root), 'results_root')

    def diagnostic_values(self) -> dict:
        return {'running': str(self.server.lock.locked()).lower(),
                'results_root': self.results_root}

    def check_output_dir(self, output_dir: str):
        """The run folder, resolved and checked; ValueError with the reason."""
        folder = confined_path(output_dir, self.results_root or None, 'output_dir')
        check_writable_dir(folder, 'output_dir')
        RunFolder(folder).stored_config()  # a corrupt config.json is refused naming it
        found = RunFolder(folder).checkpoints()
        if found:
            try:
                torch.load(found[-1][1], weights_only=True)
            except Exception as e:  # noqa: BLE001 - torch raises several types for bad files
                raise ValueError(f'{found[-1][1]} does not load ({type(e).__name__}: '
                                 f'{str(e)[:200]}); remove it to resume from the checkpoint '
                                 'before, or use another output_dir') from None
        return folder

    def goal_problems(self, goal, method: str) -> tuple[list[str], Path | None]:
        """Everything wrong with a goal (checked before any work) and its run folder."""
        problems = []
        if method not in (TrainPolicy.Goal.METHOD_LATENT,
                          TrainPolicy.Goal.METHOD_TRAJECTORY_SPACE):
            problems.append(f'unknown method {method!r}')
        if goal.iterations < 1:
            problems.append('iterations must be >= 1')
        if goal.iterations > self.max_iterations:
            problems.append(f'iterations={goal.iterations} exceeds the limit '
                            f'{self.max_iterations} (parameter max_iterations)')
        if goal.batch_size < 2:
            problems.append('batch_size must be >= 2 (advantages need a batch)')
        if goal.batch_size > self.max_batch_size:
            problems.append(f'batch_size={goal.batch_size} exceeds the limit '
                            f'{self.max_batch_size} (parameter max_batch_size)')
        if not (math.isfinite(goal.reward_target) and 0.0 <= goal.reward_target <= 1.0):
            problems.append(f'reward_target must be a finite number in [0, 1] (rewards lie '
                            f'there), got {goal.reward_target}')
        folder = None
        if not goal.output_dir:
            problems.append('output_dir is required (checkpoints and the learning curve)')
        else:
            try:
                folder = self.check_output_dir(goal.output_dir)
            except ValueError as e:
                problems.append(str(e))
        if method == TrainPolicy.Goal.METHOD_LATENT and not goal.model_id:
            problems.append('model_id is required for the latent EM')
        return problems, folder

    def run_setup(self, goal, method: str):
        """(EM config, served model id, request chunks): the latent EM selects the goal's model
        on the generator and takes its N_alpha and prior; the trajectory-space baseline needs
        no model.  The peers' request limits are read now, so that a batch of any size up to
        max_batch_size is split into requests they serve.  PeerError when the generator does
        not know the model, ValueError naming a limit no request can meet."""
        latent_dim, prior, model_id = 3, contracts.PRIOR_NORMAL, ''
        if method == TrainPolicy.Goal.METHOD_LATENT:
            info = self.generator.select(goal.model_id)
            latent_dim, prior, model_id = int(info.latent_dim), info.prior, info.model_id
        config = make_config(method, int(goal.seed), int(goal.iterations),
                             int(goal.batch_size), float(goal.reward_target),
                             latent_dim, prior, em_config=goal.em_config)
        gen = (self.generator.parameters(GENERATOR_LIMITS)
               if method == TrainPolicy.Goal.METHOD_LATENT else {})
        chunks = request_chunks(self.simulator.parameters(SIM_LIMITS), gen)
        return config, model_id, chunks

    def train(self, goal_handle, config, folder: Path, model_id: str,
              chunks: dict[str, int | None]) -> dict:
        """Algorithm 1's iterations over the graph: every episode published, feedback once per
        iteration, stopping at the next iteration boundary once a cancel is requested."""
        goal = goal_handle.request
        # A run with a non-default EM configuration gets its own id (and campaign folder).
        run_id = gc.run_id(model_id, goal.em_config, goal.seed)

        def on_episodes(batch):
            stamp = self.get_clock().now().to_msg()
            for ep in episode_messages(batch, run_id, model_id, goal.seed, stamp,
                                       self.with_images):
                self.episode_pub.publish(ep)

        def on_iteration(log):
            goal_handle.publish_feedback(TrainPolicy.Feedback(
                iteration=log.iteration + 1, iterations=int(goal.iterations),
                episodes=int(log.episodes), mean_reward=float(log.mean_reward),
                max_reward=float(log.max_reward), success_rate=float(log.success_rate)))

        return run_training(RosEnvironment(self.generator, self.simulator, model_id, chunks),
                            config,
                            folder, on_iteration=on_iteration, on_episodes=on_episodes,
                            should_stop=lambda: goal_handle.is_cancel_requested)

    def execute(self, goal_handle):
        goal = goal_handle.request
        R = TrainPolicy.Result
        result = R()

        def finish(status, message):
            return finish_goal(self, goal_handle, result, status, message,
                               f'{goal.method or "latent"} {goal.model_id}/{goal.seed}')

        method = goal.method or TrainPolicy.Goal.METHOD_LATENT
        problems, folder = self.goal_problems(goal, method)
        if problems:
            return finish(R.STATUS_INVALID_GOAL, '; '.join(problems))
        try:
            config, model_id, chunks = self.run_setup(goal, method)
        except PeerUnavailableError as e:
            return finish(R.STATUS_PEER_UNAVAILABLE, str(e))
        except PeerError as e:
            return finish(R.STATUS_INVALID_GOAL, f'unknown model {goal.model_id!r}: {e.reason}')
        except ValueError as e:
            return finish(R.STATUS_INVALID_GOAL, str(e))
        t0 = time.monotonic()
        try:
            res = self.train(goal_handle, config, folder, model_id, chunks)
        except PeerUnavailableError as e:
            return finish(R.STATUS_PEER_UNAVAILABLE, f'{e} (the run resumes from '
                                                     f'{goal.output_dir})')
        except PeerError as e:
            return finish(R.STATUS_INTERNAL_ERROR, str(e))
        except ValueError as e:
            return finish(R.STATUS_INVALID_GOAL, str(e))
        except OSError as e:
            return finish(R.STATUS_INTERNAL_ERROR, f'cannot write the run in {goal.output_dir}: '
                                                   f'{e}')
        result.max_average_reward = float(res['max_average_reward'])
        result.mean_rewards = [float(v) for v in res['mean_rewards']]
        result.success_rates = [float(v) for v in res['success_rates']]
        result.episodes = [int(v) for v in res['episodes']]
        result.episodes_to_target = int(res['episodes_to_target'])
        result.output_dir = str(folder)
        if res.get('stopped'):
            return finish(R.STATUS_CANCELLED, f'cancelled after iteration '
                                              f'{res["iterations_completed"]}; checkpoint in '
                                              f'{goal.output_dir}')
        return finish(R.STATUS_OK, f'{res["iterations_completed"]} iterations in '
                                   f'{time.monotonic() - t0:.1f} s, max average reward '
                                   f'{result.max_average_reward:.3f}')


def main(args=None) -> None:
    run_managed_node(EMTrainerNode, args=args)


if __name__ == '__main__':
    main()
