"""campaign: the whole study of the paper's Section 6 as a graph of node processes.

Stages (latent_campaign.stages; each resumable: a finished stage is never redone, a finished
item inside a stage is skipped when the stage is re-run):

1. dataset     demonstration data set (``build_demonstrations``, the simulator core)
2. models      the profile's generative models (``train_generative_model``, --jobs at a time)
3. evaluation  every model scored by the ``evaluator`` node over the graph (DiP/DiR, L3,
               precision/recall); bag ``bags/evaluation_<k>``
4. policies    EM policy training for every model x seed through ``em_trainer`` nodes (--jobs
               policy workers, each a simulator + generator + trainer of its own);
               bag ``bags/policies_<k>`` (episodes, joint states, camera)
5. baseline    the trajectory-space baseline (``baseline_iterations``); bag ``bags/baseline_<k>``
6. faithful_em EM with eqs. (8)/(9) as written (em_config 'paper') for ``faithful_seeds``
7. analysis    Pearson R with p-values and ARD per family and combined (Tables 3, 4, 6),
               the findings and the prediction of the label before training
8. report      markdown + CSV + PNG in ``report/``

    campaign --profile quick --output runs/quick        (the README's main job)
    campaign --profile paper --output runs/paper        (the paper's sizes; GPU when present)

The campaign folder holds ``manifest.json`` (config, seeds, versions, stage status).

Ctrl-C (SIGINT) or SIGTERM once: no new work starts, every running CLI child and node is
stopped (SIGINT, SIGKILL after a grace period, by PID), the stage is marked 'interrupted' with
the items that were running, one line says how to resume, exit code 130.  Twice: everything
started is killed at once.  Progress: a line per running job (epoch / EM iteration, loss /
mean reward) and ETAs from measured rates (latent_campaign.progress).
"""
from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor
import logging
import os
from pathlib import Path
import queue
import shutil
import subprocess
import sys
import time
import traceback
import zlib

from latent_campaign.manifest import DONE, Manifest
from latent_campaign.processes import (
    STOP,
    Interrupted,
    executable_path,
    share_file,
    start_child,
    stop_children,
)
from latent_campaign.profiles import PROFILES, Profile
from latent_campaign.progress import (
    Board,
    EpisodeJobs,
    Rates,
    TrainingLogTail,
    device_kind,
    model_epochs,
    model_seconds,
    projection,
    projection_lines,
)
from latent_campaign.stages import STAGES
from latent_policy_common.files import read_json, write_json

log = logging.getLogger('campaign')

EVAL_TOPICS = ('evaluation_samples', 'metrics', 'model_info')
POLICY_TOPICS = ('episodes', 'joint_states', 'camera/image_raw', 'camera/camera_info',
                 'model_info')


class StageError(RuntimeError):
    pass


def method_rate(stage: str) -> str:
    """The rate key prefix of a policy stage's episodes (latent_campaign.progress)."""
    return 'baseline' if stage == 'baseline' else 'latent'


class Campaign:
    def __init__(self, profile: Profile, folder: Path, jobs: int = 2, device: str = 'auto'):
        self.profile, self.folder, self.jobs, self.device = profile, folder, jobs, device
        self.folder.mkdir(parents=True, exist_ok=True)
        self.manifest = Manifest.open(folder, profile, list(STAGES))
        self.name = ''.join(c if c.isalnum() else '_' for c in folder.resolve().name)
        self.domain_id = int(os.environ.get('LP_CAMPAIGN_DOMAIN_ID',
                                            1 + zlib.crc32(str(folder.resolve()).encode()) % 200))
        self.logs = folder / 'logs'
        self.logs.mkdir(exist_ok=True)
        self._graph = None
        self.board = Board()
        self.rates = Rates(device_kind(device))
        self.resume_command = f'campaign --profile {profile.name} --output {folder}'
        self._stage = ''
        self._stage_t0 = 0.0
        self._interrupted_items: list[str] = []

    # --- paths -------------------------------------------------------------------------------
    @property
    def dataset(self) -> Path:
        return self.folder / 'dataset'

    @property
    def models_dir(self) -> Path:
        return self.folder / 'models'

    def metrics_path(self, model_id: str) -> Path:
        return self.folder / 'metrics' / f'{model_id}.json'

    def policy_dir(self, run_name: str, seed: int) -> Path:
        """policies/<run_name>/<seed>/: run_name is the model id, 'baseline', or
        '<model id>_paper_em' for the faithful-EM comparison (the trainer's run id)."""
        return self.folder / 'policies' / run_name / str(seed)

    def new_bag(self, stage: str) -> Path:
        """A fresh bag per attempt: a killed attempt's bag stays as it was left."""
        bags = self.folder / 'bags'
        bags.mkdir(exist_ok=True)
        k = 0
        while (bags / f'{stage}_{k}').exists():
            k += 1
        return bags / f'{stage}_{k}'

    # --- running -----------------------------------------------------------------------------
    def run(self, only: list[str] | None = None) -> int:
        todo = [s for s in STAGES if (only is None or s in only)]
        board = self.board
        board.campaign(len(todo))
        interrupted = ''
        try:
            for stage in todo:
                if STOP.requested:
                    interrupted = interrupted or 'before ' + stage
                    break
                if self.manifest.status(stage) == DONE:
                    board.write(f'[campaign] {stage}: done already (skipped)')
                    board.stage_done()
                    continue
                self.manifest.start(stage)
                self._stage, self._stage_t0 = stage, time.monotonic()
                self.update_eta()
                try:
                    with STOP.raising():
                        info = getattr(self, f'stage_{stage}')() or {}
                except Exception as e:
                    if isinstance(e, Interrupted) or STOP.requested:
                        self.mark_interrupted()
                        interrupted = stage
                        break
                    if not isinstance(e, (StageError, RuntimeError, TimeoutError, OSError,
                                          ValueError)):
                        raise
                    self.manifest.fail(stage, time.monotonic() - self._stage_t0,
                                       f'{type(e).__name__}: {e}')
                    with open(self.logs / 'campaign.log', 'a') as f:
                        f.write(f'stage {stage} failed:\n{traceback.format_exc()}\n')
                    board.write(f'[campaign] stage {stage} FAILED: {e}\n'
                                f'[campaign] finished stages are kept; re-run the same '
                                f'command to resume at {stage} (logs in {self.logs})')
                    return 1
                finally:
                    self._stage = ''
                seconds = time.monotonic() - self._stage_t0
                self.manifest.finish(stage, seconds, **info)
                board.end_stage()
                board.write(f'[campaign] {stage}: done in {seconds:.1f} s')
                board.stage_done()
        finally:
            board.close()
            self.close_graph()
            if STOP.requested:
                STOP.wait_stopped()
            self.rates.save()
        if interrupted:
            print(self.resume_line(interrupted), file=sys.stderr, flush=True)
            return 130
        print(f'[campaign] all stages done; report: {self.folder / "report" / "report.md"}')
        return 0

    def mark_interrupted(self) -> None:
        """The running stage is 'interrupted' (not failed), with the items that were running."""
        self._interrupted_items = self.board.running()
        if self._stage:
            self.manifest.interrupt(self._stage, time.monotonic() - self._stage_t0,
                                    STOP.signal_name, self._interrupted_items)

    def resume_line(self, where: str) -> str:
        items = self._interrupted_items
        return (f'[campaign] interrupted by {STOP.signal_name or "a signal"} during {where}'
                + (f' ({", ".join(items)} stopped; the rerun resumes each from its last '
                   f'checkpoint)' if items else '')
                + f'; finished work is kept. Resume with: {self.resume_command}')

    def hard_stopped(self, signal_name: str) -> None:
        """Second signal (processes.Stopper.hard_stop): record, say how to resume."""
        self.mark_interrupted()
        os.write(2, (self.resume_line(self._stage or 'the campaign') + '\n').encode())

    def update_eta(self, stage_seconds: float | None = None) -> None:
        """ETA of the stage (``stage_seconds`` when the stage knows it) and of the campaign
        (plus the projected seconds of every later long stage that is not done)."""
        proj = projection(self.profile, self.rates, self.jobs)
        if stage_seconds is None and self._stage in proj:
            full, _ = proj[self._stage]
            stage_seconds = None if full is None else max(
                0.0, full - (time.monotonic() - self._stage_t0))
        later = [s for s in STAGES[STAGES.index(self._stage) + 1:]] if self._stage else []
        rest = {s: proj[s][0] for s in later if s in proj and self.manifest.status(s) != DONE}
        total = None if stage_seconds is None else stage_seconds + sum(
            v for v in rest.values() if v is not None)
        self.board.eta(stage_seconds, total, [s for s, v in rest.items() if v is None])

    def run_cli(self, package: str, exe: str, args: list[str], log_name: str,
                on_poll=None) -> None:
        """Run an installed CLI (its own process group, PR_SET_PDEATHSIG) into
        logs/<log_name>.log; ``on_poll()`` runs every 0.5 s while it runs.  A stop request
        stops it (SIGINT, SIGKILL after the grace period) and raises Interrupted."""
        STOP.check()
        cmd = [str(executable_path(package, exe))] + args
        with open(self.logs / f'{log_name}.log', 'ab') as out:
            out.write(f'$ {" ".join(cmd)}\n'.encode())
            out.flush()
            proc = start_child(cmd, stdout=out, stderr=subprocess.STDOUT)
            try:
                while True:
                    try:
                        rc = proc.wait(0.5)
                        break
                    except subprocess.TimeoutExpired:
                        if on_poll is not None:
                            on_poll()
            except BaseException:  # Interrupted (main thread) or a failing on_poll
                stop_children([proc], STOP.grace)
                raise
        if rc != 0:
            STOP.check()  # stopped by the signal: interrupted, not failed
            tail = (self.logs / f'{log_name}.log').read_text(errors='replace')[-1500:]
            raise StageError(f'{exe} exited with {rc}:\n{tail}')

    # --- the graph ---------------------------------------------------------------------------
    def graph(self):
        if self._graph is None:
            from latent_campaign.graph import Graph
            g = Graph(self.name, self.domain_id, self.logs)
            p = self.profile
            g.add('yumi_sim', 'yumi_sim_bridge', 'yumi_sim',
                  {'execution_mode': p.execution_mode, 'seed': p.seed},
                  params_file=share_file('yumi_sim_bridge', 'config/yumi_sim.yaml'))
            g.add('trajectory_generator', 'generative_models', 'trajectory_generator',
                  {'models_dir': str(self.models_dir.resolve()), 'device': self.device})
            g.add('evaluator', 'evaluator', 'evaluator',
                  {**self.results_params(), 'overwrite_results': True})
            g.add('em_trainer', 'em_trainer', 'em_trainer',
                  {'device': self.device, **self.results_params()})
            self._graph = g
        return self._graph

    def results_params(self) -> dict:
        """The evaluator and trainers write only inside the campaign folder (the evaluator may
        replace a result: the campaign itself decides what to redo on resume)."""
        return {'results_root': str(self.folder.resolve())}

    def policy_workers(self) -> list[str]:
        """Sub-namespaces of the policy workers ('' = the main graph's trainer): ``--jobs``
        of them, each with a simulator, generator and trainer of its own, so ``--jobs`` policy
        runs train at once.  A run's numbers do not depend on the worker that trains it."""
        g = self.graph()
        workers = ['']
        for k in range(1, max(1, self.jobs)):
            ns = f'w{k}'
            g.add(f'yumi_sim_{ns}', 'yumi_sim_bridge', 'yumi_sim',
                  {'execution_mode': self.profile.execution_mode, 'seed': self.profile.seed},
                  params_file=share_file('yumi_sim_bridge', 'config/yumi_sim.yaml'),
                  sub_namespace=ns)
            g.add(f'trajectory_generator_{ns}', 'generative_models', 'trajectory_generator',
                  {'models_dir': str(self.models_dir.resolve()), 'device': self.device},
                  sub_namespace=ns)
            g.add(f'em_trainer_{ns}', 'em_trainer', 'em_trainer',
                  {'device': self.device, **self.results_params()}, sub_namespace=ns)
            workers.append(ns)
        return workers

    def close_graph(self) -> None:
        if self._graph is not None:
            self._graph.close()
            self._graph = None

    def record(self, stage: str, topics):
        g = self.graph()
        bag = self.new_bag(stage)
        g.add(f'recorder_{stage}', 'latent_campaign', 'bag_recorder',
              {'bag_path': str(bag.resolve()), 'split_seconds': 2.0,
               'topics': '[' + ','.join(topics) + ']'})
        self._wait_recorder(g, topics)
        return bag

    def _wait_recorder(self, g, topics, timeout: float = 60.0) -> None:
        """Block until the recorder subscribes to every wanted topic that has a publisher, so
        that no message of the stage is published before the bag can hold it."""
        names = [g.node.resolve_topic_name(t) for t in topics]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            g.check_alive()
            missing = [t for t in names if g.node.get_publishers_info_by_topic(t) and not any(
                i.node_name == 'bag_recorder' for i in g.node.get_subscriptions_info_by_topic(t))]
            if not missing:
                time.sleep(0.3)  # matching completes shortly after discovery
                return
            time.sleep(0.1)
        raise StageError(f'the bag recorder did not subscribe to {missing} within {timeout} s')

    def stop_recording(self, stage: str) -> None:
        if self._graph is not None:
            self._graph.stop(f'recorder_{stage}')

    # --- stages ------------------------------------------------------------------------------
    def stage_dataset(self):
        p = self.profile
        if (self.dataset / 'metadata.json').is_file():
            meta = read_json(self.dataset / 'metadata.json')
            if meta.get('size') == p.dataset_size and meta.get('seed') == p.seed:
                return {'size': meta['size']}
            raise StageError(f'{self.dataset} holds another data set (size {meta.get("size")})')
        self.board.stage('dataset', 1, 0, 'data set')
        self.run_cli('yumi_sim_bridge', 'build_demonstrations',
                     ['--output', str(self.dataset), '--size', str(p.dataset_size),
                      '--seed', str(p.seed), '--no-progress'], 'dataset')
        self.board.item_done()
        return {'size': p.dataset_size}

    def stage_models(self):
        p = self.profile
        todo = [m for m in p.models if not (self.models_dir / m / 'spec.json').is_file()]
        self.board.stage('models', len(p.models), len(p.models) - len(todo), 'model')
        left = {m: model_epochs(p, m) for m in todo}  # epochs still to train, for the ETA

        started: set[str] = set()

        def eta() -> None:
            secs = [model_seconds(p, m, n, self.rates, started=m in started)
                    for m, n in left.items()]
            self.update_eta(None if None in secs else sum(secs) / max(1, min(
                self.jobs, len(left))))

        def train(model_id: str) -> None:
            if STOP.requested:
                return
            epochs = model_epochs(p, model_id)
            key = 'vae_epoch' if model_id.startswith('VAE') else 'gan_epoch'
            log = TrainingLogTail(self.models_dir / model_id / 'training_log.csv')
            self.board.job_start(model_id, epochs, 'epoch')
            t0, trained = time.monotonic(), [0.0]  # wall clock; seconds in its epochs

            def poll() -> None:
                for row in log.rows():
                    started.add(model_id)
                    trained[0] += float(row['seconds'])
                    self.rates.measure(key, float(row['seconds']), p.dataset_size / 1000)
                    left[model_id] = epochs - int(row['epoch'])
                    loss = ('loss', 'kl') if 'loss' in row else ('g_loss', 'd_real')
                    self.board.job(model_id, int(row['epoch']),
                                   ' '.join(f'{k} {float(row[k]):.4g}' for k in loss))
                eta()

            self.run_cli('generative_models', 'train_generative_model',
                         ['--dataset', str(self.dataset), '--model', model_id,
                          '--output', str(self.models_dir),
                          '--profile', p.train_config,
                          '--epochs', str(epochs), '--seed', str(p.seed),
                          '--device', self.device, '--threads', '1', '--no-progress'],
                         f'train_{model_id}', on_poll=poll)
            poll()
            # Start-up and finish (torch, data set, checkpoints, the final model) per model.
            self.rates.measure('model_start', time.monotonic() - t0 - trained[0], 1)
            left.pop(model_id, None)
            self.board.job_end(model_id)
            self.board.item_done()

        pool = ThreadPoolExecutor(max_workers=max(1, self.jobs))
        try:
            for f in [pool.submit(train, m) for m in todo]:
                f.result()
        finally:  # on a stop: queued trainings never start, running ones are being stopped
            pool.shutdown(wait=True, cancel_futures=True)
        STOP.check()
        return {'models': list(p.models)}

    def stage_evaluation(self):
        from latent_policy_msgs.action import EvaluateModel
        p = self.profile
        todo = [m for m in p.models if not self.metrics_path(m).is_file()]
        if not todo:
            return {'models': list(p.models)}
        g = self.graph()
        client = g.action_client(EvaluateModel, 'evaluate_model')
        g.wait_for_action(client, 120.0)  # the nodes are up: their publishers exist
        bag = self.record('evaluation', EVAL_TOPICS)
        self.board.stage('evaluation', len(p.models), len(p.models) - len(todo), 'model')
        rate_key = f'evaluation/{p.name}'
        for k, model_id in enumerate(todo):
            rate, _ = self.rates.get(rate_key)
            self.update_eta(None if rate is None else rate * (len(todo) - k))
            self.board.job_start(model_id, 0, '')
            t0 = time.monotonic()
            goal = EvaluateModel.Goal(
                model_id=model_id, seed=p.seed, dataset_path=str(self.dataset.resolve()),
                output_dir=str((self.folder / 'metrics').resolve()), gamma=p.gamma,
                num_interventions=p.num_interventions,
                samples_per_intervention=p.samples_per_intervention, resamples=p.resamples,
                permutations=p.permutations, eta=p.eta, l3_anchors=p.l3_anchors,
                l3_points=p.l3_points, l3_train=p.l3_train, l3_epsilon=p.l3_epsilon,
                pr_samples=p.pr_samples, pr_k=p.pr_k)
            res = g.run_action(client, goal, feedback=lambda f, m=model_id: self.board.job(
                m, 0, f'{f.stage} {f.progress:.0%}'))
            if res.status != EvaluateModel.Result.STATUS_OK:
                raise StageError(f'evaluation of {model_id} failed: {res.message}')
            self.rates.measure(rate_key, time.monotonic() - t0, 1)
            self.board.job_end(model_id)
            self.board.item_done()
        self.flush_and_stop('evaluation')
        return {'models': list(p.models), 'bag': str(bag)}

    def flush_and_stop(self, stage: str) -> None:
        time.sleep(0.5)  # the last messages reach the recorder
        self.stop_recording(stage)

    def _train_policies(self, stage: str, runs: list[tuple[str, str, int]],
                        iterations: int | None = None, em_config: str = ''):
        """Train ``runs`` = [(model id, method, seed)] on the policy workers, ``len(workers)``
        at a time; each finished run writes policies/<run name>/<seed>/run.json."""
        from latent_policy_msgs.action import TrainPolicy
        p = self.profile
        iterations = iterations or p.em_iterations
        suffix = f'_{em_config}_em' if em_config else ''

        def run_name(model_id):
            return model_id + suffix

        todo = [(m, meth, s) for (m, meth, s) in runs
                if not (self.policy_dir(run_name(m), s) / 'run.json').is_file()]
        if not todo:
            return {}
        g = self.graph()
        workers = self.policy_workers()[:max(1, len(todo))]
        clients = {}
        for w in workers:
            clients[w] = g.action_client(TrainPolicy,
                                         f'{w}/train_policy' if w else 'train_policy')
            g.wait_for_action(clients[w], 120.0)  # the nodes are up: their publishers exist
        topics = [f'{w}/{t}' if w else t for w in workers for t in POLICY_TOPICS]
        bag = self.record(stage, topics)
        best = self._track_best_episode(g, workers)
        self.board.stage(stage, len(runs), len(runs) - len(todo), 'run')
        jobs = EpisodeJobs(self.board, self.rates, f'{method_rate(stage)}_episode',
                           {f'{run_name(m)}/{s}': iterations * p.em_batch_size
                            for m, _, s in todo}, len(workers), self.update_eta)
        free: queue.Queue = queue.Queue()
        for w in workers:
            free.put(w)
        failed: list[str] = []

        def train(model_id, method, seed):
            if failed:  # a run failed: start no new one, the stage fails with its reason
                return
            w = free.get()
            key = f'{run_name(model_id)}/{seed}'
            try:
                STOP.check()  # stopping: start no new run
                jobs.start(key, iterations)
                out = self.policy_dir(run_name(model_id), seed)
                goal = TrainPolicy.Goal(method=method,
                                        model_id='' if method != 'latent' else model_id,
                                        seed=seed, iterations=iterations,
                                        batch_size=p.em_batch_size,
                                        reward_target=p.reward_target,
                                        output_dir=str(out.resolve()), em_config=em_config)
                res = g.run_action(clients[w], goal,
                                   feedback=lambda f: jobs.feedback(key, f))
                if res.status != TrainPolicy.Result.STATUS_OK:
                    failed.append(f'policy training {key} failed: {res.message}')
                    return
                write_json(out / 'run.json', {
                    'model_id': model_id, 'method': method, 'seed': seed,
                    'em_config': em_config or 'tuned',
                    'max_average_reward': res.max_average_reward,
                    'mean_rewards': list(res.mean_rewards),
                    'success_rates': list(res.success_rates),
                    'episodes': [int(e) for e in res.episodes],
                    'episodes_to_target': int(res.episodes_to_target),
                    'reward_target': p.reward_target})
                jobs.done(key)
            finally:
                free.put(w)

        with ThreadPoolExecutor(max_workers=len(workers)) as pool:
            for f in [pool.submit(train, *r) for r in todo]:
                f.result()
        if failed:
            raise StageError('; '.join(failed))
        shown = self.showcase(g, best)
        self.flush_and_stop(stage)
        return {'bag': str(bag), 'showcase': shown, 'workers': len(workers)}

    def _track_best_episode(self, g, workers) -> dict:
        import threading

        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from latent_policy_msgs.msg import Episode
        best: dict = {}
        lock = threading.Lock()  # the client's executor has two threads

        def on_episode(ep):
            with lock:
                if ep.reward > best.get('reward', -1.0):
                    best.update(reward=ep.reward, scene_seed=ep.scene_seed, run_id=ep.run_id,
                                trajectory=ep.trajectory.data,
                                task_state=[ep.task_state.x, ep.task_state.y,
                                            ep.task_state.theta])
        best['_subs'] = [g.node.create_subscription(
            Episode, f'{w}/episodes' if w else 'episodes', on_episode,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)) for w in workers]
        return best

    def showcase(self, g, best: dict) -> dict:
        """Put the stage's best episode into its bag the way a robot would show it: the scene's
        camera image (640 x 480) on camera/image_raw, then its trajectory executed as a motion
        (one joint state per 0.1 s on joint_states)."""
        from latent_policy_common import contracts
        from latent_policy_common.conversions import to_float64_list
        from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene
        for sub in best.pop('_subs'):
            g.node.destroy_subscription(sub)
        if 'trajectory' not in best:
            return {}
        reset = g.node.create_client(ResetScene, 'reset_scene')
        execute = g.node.create_client(ExecuteTrajectories, 'execute_trajectories')
        g.wait_for_service(reset)
        r = g.call(reset, ResetScene.Request(seed=best['scene_seed'], publish_image=True,
                                             image_width=640, image_height=480))
        if r.status != 0:
            raise StageError(f'showcase reset failed: {r.message}')
        e = g.call(execute, ExecuteTrajectories.Request(
            num_trajectories=1, num_joints=contracts.NUM_JOINTS, num_steps=contracts.NUM_STEPS,
            trajectories=best['trajectory'], task_states=to_float64_list(best['task_state']),
            as_motion=True), timeout=60.0)
        if e.status != 0:
            raise StageError(f'showcase motion failed: {e.message}')
        return {'run_id': best['run_id'], 'scene_seed': int(best['scene_seed']),
                'reward': float(e.rewards[0])}

    def stage_policies(self):
        p = self.profile
        return self._train_policies('policies', [(m, 'latent', s) for m in p.models
                                                 for s in p.policy_seeds])

    def stage_baseline(self):
        p = self.profile
        if not p.baseline:
            return {'skipped': True}
        return self._train_policies('baseline', [('baseline', 'trajectory_space', s)
                                                 for s in p.baseline_seeds or p.policy_seeds],
                                    iterations=p.baseline_iterations or p.em_iterations)

    def stage_faithful_em(self):
        """The EM configuration of eqs. (8)/(9) as written (em_trainer.em.em_config_overrides
        'paper') on every model, for the profile's faithful_seeds: does the model ranking
        survive the tuned defaults?"""
        p = self.profile
        if not p.faithful_seeds:
            return {'skipped': True}
        return self._train_policies('faithful_em', [(m, 'latent', s) for m in p.models
                                                    for s in p.faithful_seeds],
                                    em_config='paper')

    def stage_analysis(self):
        from latent_campaign.report import analyse
        self.close_graph()
        analysis = analyse(self.folder, self.profile)
        write_json(self.folder / 'metrics' / 'analysis.json', analysis)
        return {}

    def stage_report(self):
        from latent_campaign.replay import replay_campaign
        from latent_campaign.report import write_report
        replay = replay_campaign(self.folder)
        write_json(self.folder / 'report' / 'replay.json', replay)
        bad = [r for r in replay['evaluations'] + replay['curves'] if r['status'] == 'mismatch']
        path = write_report(self.folder, self.profile)
        if bad:
            raise StageError(f'offline replay of the bags disagrees with the online results '
                             f'for {[r.get("model_id") or r.get("run_id") for r in bad]}')
        return {'report': str(path), 'replayed': len(replay['evaluations']) +
                len(replay['curves'])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--profile', choices=sorted(PROFILES), default='quick')
    ap.add_argument('--output', help='campaign folder (default: runs/<profile>)')
    ap.add_argument('--stages', nargs='+', choices=STAGES, help='run only these stages')
    ap.add_argument('--fresh', action='store_true',
                    help='delete the campaign folder first (everything in it is lost)')
    ap.add_argument('--jobs', type=int, default=2,
                    help='parallel model trainings and policy workers')
    ap.add_argument('--device', default='auto', help='torch device: auto (GPU when present), '
                                                     'cpu, cuda')
    ap.add_argument('--log-level', default='WARNING')
    ap.add_argument('--grace', type=float, default=5.0,
                    help='seconds a stopped child gets after SIGINT before SIGKILL')
    args = ap.parse_args(argv)
    STOP.install(grace=args.grace)  # Ctrl-C / SIGTERM from here on: a clean stop, exit 130
    logging.basicConfig(level=args.log_level, format='%(levelname)s %(name)s: %(message)s')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    folder = Path(args.output or f'runs/{args.profile}')
    if args.fresh and folder.exists():
        shutil.rmtree(folder)
    profile = PROFILES[args.profile]
    print(f'[campaign] profile {profile.name} -> {folder} (ROS namespace /{folder.name}, '
          f'stages: {", ".join(args.stages or STAGES)})')
    try:
        camp = Campaign(profile, folder, jobs=args.jobs, device=args.device)
    except ValueError as e:
        print(f'[campaign] {e}', file=sys.stderr)
        return 2
    camp.resume_command = ' '.join(
        ['campaign', '--profile', profile.name, '--output', str(folder)]
        + (['--stages', *args.stages] if args.stages else [])
        + ([f'--jobs {args.jobs}'] if args.jobs != 2 else [])
        + ([f'--device {args.device}'] if args.device != 'auto' else []))
    STOP.on_hard_stop = camp.hard_stopped
    for line in projection_lines(profile, camp.rates, args.jobs):
        print(line, flush=True)
    return camp.run(args.stages)


if __name__ == '__main__':
    sys.exit(main())
