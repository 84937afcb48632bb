"""deploy: a trained visuomotor policy on a robot-like graph of managed nodes, seeded trials.

    deploy --policy runs/quick/policies/VAE5/0 --trials 50
    deploy --bundle runs/deploy/VAE5_0/bundle --trials 20 --mode physics --realtime

1. exports the policy bundle (``export_policy``) unless ``--bundle`` is given;
2. starts ``yumi_sim``, ``trajectory_generator`` (serving the bundle's generator),
   ``visuomotor_policy``, a ``lifecycle_manager`` and a ``bag_recorder`` as separate processes
   from their installed executables, in namespace /deploy on a domain of their own (LOCALHOST
   discovery), the managed nodes with ``autostart:=false``;
3. brings the managed nodes up through the lifecycle_manager (STARTUP: configure all, then
   activate all, in that order; a refusal stops deploy naming the node);
4. runs the trials: one PickObject goal per held-out scene seed (em_trainer's evaluation seed
   stream, disjoint from the training scenes), the policy's mean action unless ``--sample``;
   a trial whose pick ends in an error (e.g. the simulator died) is reported as lost, and when a
   node process has exited the remaining trials are not run;
5. (kinematic mode, mean actions) the trainer's in-process evaluation of the same policy on the
   same seeds (EMTrainer.evaluate over the cores), for the reward comparison and throughput;
6. shuts the managed nodes down through the manager (deactivate, cleanup, shutdown in reverse
   order) and stops the graph; renders the first trials as the camera sees them.

The output folder (never overwritten) holds ``summary.json`` (success rate and mean reward with
Wilson 95% intervals, lost trials, the in-process comparison, throughput, median latencies),
``trials/<k>.json``, ``bag/`` (MCAP: images, controller trajectories, joint states, outcomes,
diagnostics), ``video.mp4``, ``contact_sheet.png``, ``graph.json`` (node PIDs) and ``logs/``.
Exit status 0 when every trial completed, 1 when a trial was lost, 2 on a usage error.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import time
import zlib

import numpy as np
import torch

from em_trainer.em import EMTrainer, evaluation_seeds
from em_trainer.local_env import LocalEnvironment
from latent_deploy import video
from latent_deploy.bundle import BundleError, PolicyBundle, default_model, export_bundle
from latent_deploy.trials import summarize_trials
from latent_policy_bringup.graphs import GRAPHS
from latent_policy_commander.commander import LIFECYCLE, PICK, Commander, GoalFailed
from latent_policy_commander.graph import Graph
from latent_policy_common import contracts
from latent_policy_common import graph_contract as gc
from latent_policy_common.conversions import controller_msg_to_trajectory
from latent_policy_common.domains import claim_domain_id
from latent_policy_common.files import write_json
from yumi_sim_bridge.kinematics import joint_path
from yumi_sim_bridge.simulator import YumiSim

GRAPH = GRAPHS['deploy']  # the deployed graph's nodes and parameters (latent_policy_bringup)
NAMESPACE = GRAPH.namespace
BAG_TOPICS = tuple(GRAPH.node('bag_recorder').parameters['topics'])
STATUS_NAMES = {0: 'OK', 1: 'INVALID_GOAL', 2: 'NOT_ACTIVE', 3: 'BUSY', 4: 'BAD_IMAGE',
                5: 'PEER_UNAVAILABLE', 6: 'TIMEOUT', 7: 'CANCELLED', 8: 'INTERNAL_ERROR',
                9: 'INTERRUPTED'}
STATUS_NO_RESULT = -1  # the policy node gave no result at all (it died or hung)


def say(msg: str) -> None:
    print(f'[deploy] {msg}', flush=True)


def trial_record(index: int, seed: int, res, no_result_reason: str) -> dict:
    if res is None:
        return {'index': index, 'seed': int(seed), 'status': STATUS_NO_RESULT,
                'status_name': 'NO_RESULT', 'message': no_result_reason, 'reward': None,
                'success': None}
    rec = {'index': index, 'seed': int(seed), 'status': int(res.status),
           'status_name': STATUS_NAMES.get(int(res.status), str(res.status)),
           'message': res.message}
    if res.status == 0:
        rec.update(reward=float(res.reward), success=bool(res.success),
                   alpha=[float(a) for a in res.alpha], end_state=list(res.end_state),
                   task_state=[res.task_state.x, res.task_state.y, res.task_state.theta])
    else:
        rec.update(reward=None, success=None)
    rec['latency_s'] = {k: float(getattr(res, f'latency_{k}')) for k in (
        'reset', 'policy', 'generate', 'sent', 'execute', 'total')}
    return rec


def motion_of(states: np.ndarray, trajectory_msg) -> np.ndarray:
    """The (80, 7) joint path of a trial: the motion's joint_states as the simulator published
    them, or (when some were not received) the kinematic integration of the trajectory sent."""
    if states.shape == (contracts.NUM_STEPS + 1, contracts.NUM_JOINTS):
        return states
    return joint_path(controller_msg_to_trajectory(trajectory_msg))


def in_process_evaluation(bundle, seeds: np.ndarray, mode: str) -> dict:
    """The trainer's own evaluation (EMTrainer.evaluate, mean actions) of the bundle's policy on
    ``seeds`` with in-process cores, on one torch thread as the nodes run (``threads`` 1):

    * ``per_scene``: one scene per call, as the deployed graph acts (one image at a time);
    * ``batched``: all scenes in one call (the trainer's fast path).  float32 matrix products
      of a batch round differently from those of a single row (~1e-7 in alpha and tau), so
      these rewards differ from the per-scene ones in the 7th digit.
    """

    torch.set_num_threads(1)
    out = {}
    with YumiSim() as sim:
        trainer = EMTrainer(LocalEnvironment(sim, bundle.generator(), mode), bundle.config)
        trainer.pi.load_state_dict(bundle.pi.state_dict())
        for name, chunks in (('per_scene', [seeds[i:i + 1] for i in range(len(seeds))]),
                             ('batched', [seeds])):
            t0 = time.perf_counter()
            rewards = np.concatenate([trainer.evaluate(c, policy='image', deterministic=True)
                                      ['rewards'] for c in chunks])
            out[name] = (rewards.astype(np.float64), time.perf_counter() - t0)
    return out


def render_video(out: Path, records: list[dict], motions: dict[int, np.ndarray],
                 bundle_spec: dict) -> list[str]:
    clips = []
    with YumiSim() as sim:
        for rec in records:
            path = motions.get(rec['index'])
            if path is None or len(path) == 0:
                continue
            title = f'{bundle_spec["model_id"]} trial {rec["index"] + 1}'
            outcome = (f'reward {rec["reward"]:.3f} {"SUCCESS" if rec["success"] else "miss"}'
                       if rec['status'] == 0 else f'LOST: {rec["status_name"]}')
            clips.append((video.render_trial(sim, rec['seed'], path), title, outcome))
    if not clips:
        return []
    video.write_mp4([f for c in clips for f in video.labelled(*c)], out / 'video.mp4')
    video.write_png(video.contact_sheet(clips), out / 'contact_sheet.png')
    return ['video.mp4', 'contact_sheet.png']


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument('--policy', help='EM run folder (policies/<model>/<seed>)')
    src.add_argument('--bundle', help='a bundle folder made by export_policy')
    ap.add_argument('--iteration', type=int, default=-1, help='checkpoint (default: latest)')
    ap.add_argument('--model', help='model id/folder of --policy (default: its parent name)')
    ap.add_argument('--models-dir', help="registry of --policy's model (default: the "
                    "campaign's models/)")
    ap.add_argument('--trials', type=int, default=50)
    ap.add_argument('--seed', type=int, help="held-out scene seed stream (default: the run's "
                    'seed)')
    ap.add_argument('--mode', choices=('kinematic', 'physics'), default='kinematic')
    ap.add_argument('--sample', action='store_true', help='sample alpha instead of the mean')
    ap.add_argument('--realtime', action='store_true',
                    help='play each motion at 0.1 s per step (7.9 s a trial)')
    ap.add_argument('--timeout', type=float, default=0.0,
                    help='time limit of one pick (s; default 30, +8 with --realtime)')
    ap.add_argument('--video-trials', type=int, default=3, help='trials in the video (0: none)')
    ap.add_argument('--output', help='output folder (default runs/deploy/<model>_<seed>)')
    ap.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID of the graph (default: a '
                    'free id (latent_policy_common.domains) near a hash of the output folder)')
    ap.add_argument('--no-compare', action='store_true',
                    help='skip the in-process evaluation')
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error('--trials must be >= 1')
    return args


def prepare_bundle(args):
    """(output folder, bundle folder, PolicyBundle): the given bundle, or one exported from the
    policy run into <output>/bundle; the output folder must be new or empty."""
    if args.policy:
        model_id, _ = default_model(Path(args.policy))
        name = f'{Path(args.model).name if args.model else model_id}_' \
               f'{Path(args.policy).resolve().name}'
    else:
        name = Path(args.bundle).resolve().name
    out = Path(args.output or Path('runs') / 'deploy' / name)
    if out.exists() and any(out.iterdir()):
        raise BundleError(f'{out} exists and is not empty (deploy never overwrites; choose '
                          'another --output)')
    out.mkdir(parents=True, exist_ok=True)
    bundle_dir = Path(args.bundle) if args.bundle else export_bundle(
        args.policy, out / 'bundle', args.models_dir, args.model, args.iteration)
    return out, bundle_dir, PolicyBundle(bundle_dir)


def bring_up(g, args, bundle, bundle_dir: Path, out: Path, timeout: float) -> Commander:
    """The robot-like graph in ``g`` (GRAPHS['deploy']): simulator, generator and policy as
    managed nodes (configured and activated here through the graph's lifecycle_manager) and the
    bag recorder, subscribed to every topic; its commander."""
    cmd = Commander(g)
    bag = (out / 'bag').resolve()
    g.add_graph(GRAPH, {'execution_mode': args.mode, 'motion_realtime': args.realtime,
                        'models_dir': str(bundle.models_dir.resolve()),
                        'model': bundle.model_id, 'bundle': str(bundle_dir.resolve()),
                        'pick_timeout': timeout, 'bag_path': str(bag)})
    cmd.recorder_started(bag, BAG_TOPICS)
    write_json(out / 'graph.json', {'domain_id': g.domain_id, 'namespace': NAMESPACE,
                                    'nodes': {n: p.pid for n, p in g.procs.items()}})
    say(f'graph: {", ".join(g.procs)} (ROS_DOMAIN_ID {g.domain_id}, namespace {NAMESPACE})')
    cmd.watch_motion()
    cmd.wait_until_ready(LIFECYCLE, 90.0)
    cmd.wait_until_ready(PICK, 90.0)
    lifecycle(cmd, cmd.lifecycle_up, timeout=600.0)
    cmd.wait_for_recorder()
    return cmd


def lifecycle(cmd: Commander, command, timeout: float) -> None:
    """``command`` (the commander's lifecycle_up or lifecycle_down: through the graph's
    lifecycle_manager), each transition made said; a refusal raises naming the node and its
    log."""
    try:
        command(timeout=timeout, on_transition=say)
    except GoalFailed as e:
        raise RuntimeError(f'{e.message} (see {cmd.graph.log_dir / (e.node + ".log")})') from e


def run_trials(dg: Commander, g, seeds, args, timeout: float, out: Path):
    """One pick goal per held-out scene seed, each trial's record written as it ends; stops
    early when a node died.  Returns (records, motions of the video trials, seconds)."""
    records: list[dict] = []
    motions: dict[int, np.ndarray] = {}
    t_trials = time.perf_counter()
    for i, s in enumerate(seeds):
        dg.take_motion()
        res = dg.pick(int(s), args.sample, int(s) ^ 0x5EED, timeout)
        rec = trial_record(i, int(s), res, f'no result from visuomotor_policy within '
                           f'{timeout + 15:.0f} s')
        if i < args.video_trials and res is not None and res.status == 0:
            motions[i] = motion_of(dg.take_motion(), res.trajectory)
        records.append(rec)
        write_json(out / 'trials' / f'{i:04d}.json', rec)
        if rec['status'] == 0:
            lat = rec['latency_s']
            say(f'trial {i + 1}/{len(seeds)} seed {s}: reward {rec["reward"]:.4f} '
                f'{"success" if rec["success"] else "miss"} (image->trajectory '
                f'{lat["sent"] * 1e3:.1f} ms, execute {lat["execute"] * 1e3:.1f} ms)')
            continue
        say(f'trial {i + 1}/{len(seeds)} seed {s}: LOST ({rec["status_name"]}: '
            f'{rec["message"]})')
        dead = [n for n, p in g.procs.items() if not p.alive()]
        if dead:
            exits = ', '.join(f'{n} (exit {g.procs[n].proc.returncode})' for n in dead)
            say(f'node(s) {exits} exited; the remaining {len(seeds) - i - 1} trials are '
                'not run')
            break
    return records, motions, time.perf_counter() - t_trials


def compare_in_process(summary: dict, bundle, seeds, records: list[dict], mode: str) -> None:
    """summary['in_process']: the same seeds evaluated in this process (EMTrainer.evaluate per
    scene and batched) against the deployed rewards."""
    evals = in_process_evaluation(bundle, seeds[:len(records)], mode)
    done = [r for r in records if r['status'] == 0]
    dep = np.array([r['reward'] for r in done])
    summary['in_process'] = {}
    for name, (rewards, secs) in evals.items():
        ref = rewards[[r['index'] for r in done]]
        summary['in_process'][name] = {
            'mean_reward': float(ref.mean()) if len(done) else float('nan'),
            'rewards': rewards.tolist(),
            'max_abs_reward_difference': float(np.max(np.abs(dep - ref))) if len(done)
            else float('nan'),
            'identical': bool(len(done) and np.array_equal(dep, ref)),
            'trials_per_s': len(rewards) / secs}
    ps, bt = summary['in_process']['per_scene'], summary['in_process']['batched']
    say(f'in-process evaluation (EMTrainer.evaluate) on the same seeds: mean reward '
        f'{ps["mean_reward"]:.4f}; deployed rewards '
        f'{"identical to" if ps["identical"] else "DIFFER from"} the per-scene evaluation '
        f'(max |diff| {ps["max_abs_reward_difference"]:.3g}); batched evaluation max |diff| '
        f'{bt["max_abs_reward_difference"]:.3g} (float32 batch rounding)')
    say(f'throughput: deployed graph {summary["deployed_trials_per_s"]:.2f} trials/s; '
        f'in-process {ps["trials_per_s"]:.1f} trials/s per scene, {bt["trials_per_s"]:.1f} '
        'batched')


def say_summary(summary: dict, out: Path) -> None:
    lo, hi = summary['success_rate_wilson95']
    mlo, mhi = summary['mean_reward_wilson95']
    if summary['completed']:
        say(f'success rate {summary["success_rate"]:.3f} [{lo:.3f}, {hi:.3f}], mean reward '
            f'{summary["mean_reward"]:.4f} [{mlo:.4f}, {mhi:.4f}] (Wilson 95%) over '
            f'{summary["completed"]} completed trials; {summary["lost"]} lost')
    else:
        say(f'no trial completed; {summary["lost"]} lost')
    say(f'wrote {out}: summary.json, trials/, bag/, {", ".join(summary["files"]) or "no video"}')
    print(json.dumps({k: summary[k] for k in ('completed', 'lost', 'success_rate',
                                              'mean_reward')}))


def main(argv=None) -> int:
    args = parse_args(argv)
    t_start = time.monotonic()
    try:
        out, bundle_dir, bundle = prepare_bundle(args)
    except (ValueError, FileNotFoundError) as e:
        print(f'deploy: {e}', file=sys.stderr)
        return 2
    spec = bundle.spec
    seed = args.seed if args.seed is not None else bundle.config.seed
    seeds = evaluation_seeds(seed, args.trials)
    say(f'bundle {bundle_dir} ({spec["model_id"]}, N_alpha {spec["latent_dim"]}, iteration '
        f'{spec["source"]["iteration"]}); {args.trials} trials on held-out scenes of seed '
        f'{seed}, {args.mode} mode, {"sampled" if args.sample else "mean"} actions')
    timeout = args.timeout or (38.0 if args.realtime else 30.0)
    domain = args.domain_id or int(os.environ.get('LP_DEPLOY_DOMAIN_ID', 0))
    if not domain:  # a free one near the output folder's hash, held while the graph runs
        claim = claim_domain_id(1 + zlib.crc32(str(out.resolve()).encode()) % 100)
        domain = claim.domain_id

    g = Graph(NAMESPACE, domain, out / 'logs')
    records: list[dict] = []
    motions: dict[int, np.ndarray] = {}
    summary: dict = {}
    try:
        dg = bring_up(g, args, bundle, bundle_dir, out, timeout)
        records, motions, trials_s = run_trials(dg, g, seeds, args, timeout, out)
        summary = summarize_trials(records)
        summary.update(planned_trials=len(seeds), seed=seed, mode=args.mode,
                       sampled=args.sample, realtime=args.realtime,
                       bundle=str(bundle_dir), model_id=spec['model_id'],
                       deployed_trials_per_s=summary['completed'] / trials_s if trials_s else 0)
        done = [r for r in records if r['status'] == 0]
        if done:
            for k in ('policy', 'generate', 'sent', 'execute', 'total'):
                summary[f'median_latency_{k}_s'] = float(np.median(
                    [r['latency_s'][k] for r in done]))
        # The recorder may lag the last outcome by a moment: let it take every outcome of a
        # completed trial before the graph stops (as the campaign's jobs do).
        dg.flush_recorder(gc.SCENE_OUTCOME.name, len(done), timeout=30.0)
        if not summary['lost']:
            lifecycle(dg, dg.lifecycle_down, timeout=120.0)
    finally:
        g.close()
    if args.mode == 'kinematic' and not args.sample and not args.no_compare and records:
        compare_in_process(summary, bundle, seeds, records, args.mode)
    videos = [r for r in records if r['index'] in motions]
    summary['files'] = render_video(out, videos, motions, spec) if videos else []
    summary['wall_s'] = time.monotonic() - t_start
    write_json(out / 'summary.json', summary)
    say_summary(summary, out)
    return 1 if summary['lost'] or summary['completed'] < len(seeds) else 0

if __name__ == '__main__':
    sys.exit(main())
