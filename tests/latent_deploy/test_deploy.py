"""`deploy` end to end (separate processes, installed executables): the deployed trials'
rewards equal the trainer's in-process evaluation of the same policy on the same held-out
seeds (kinematic mode), with bag, video and Wilson intervals; a kill -9 of the simulator
mid-trial gives the pick an error result within its timeout and deploy reports the lost trial
instead of hanging."""
from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import time

import numpy as np

from lp_testing import executable_path


def _deploy(node_env, domain, out: Path, run: Path, models: Path, *extra) -> subprocess.Popen:
    cmd = [str(executable_path('latent_deploy', 'deploy')), '--policy', str(run),
           '--models-dir', str(models), '--model', 'VAE1', '--output', str(out),
           '--domain-id', str(domain), *extra]
    return subprocess.Popen(cmd, env=node_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def test_deploy_trials_equal_in_process_evaluation(node_env, ros_domain_id, tiny_policy,
                                                   tmp_path):
    import torch

    from em_trainer.em import EMTrainer, evaluation_seeds
    from em_trainer.local_env import LocalEnvironment
    from em_trainer.runs import RunFolder
    from generative_models.registry import load_model
    from yumi_sim_bridge.simulator import YumiSim
    run, models = tiny_policy
    out = tmp_path / 'deploy'
    proc = _deploy(node_env, ros_domain_id, out, run, models, '--trials', '6',
                   '--video-trials', '1')
    try:
        text, _ = proc.communicate(timeout=600)  # ~40 s on an idle 2-core machine
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, text
    assert 'visuomotor_policy: inactive --activate--> active' in text
    assert 'yumi_sim: inactive --cleanup--> unconfigured' in text
    summary = json.loads((out / 'summary.json').read_text())
    trials = [json.loads((out / 'trials' / f'{i:04d}.json').read_text()) for i in range(6)]
    rewards = np.array([t['reward'] for t in trials])
    # The trainer's own evaluation, independently of deploy: run checkpoint, one scene at a
    # time, one torch thread (as the nodes run).
    torch.set_num_threads(1)
    seeds = evaluation_seeds(3, 6)
    assert [t['seed'] for t in trials] == [int(s) for s in seeds]
    with YumiSim() as sim:
        trainer = EMTrainer(LocalEnvironment(sim, load_model(models / 'VAE1')), _config(run))
        RunFolder(run).load_latest(trainer)
        ref = np.array([trainer.evaluate(seeds[i:i + 1])['rewards'][0] for i in range(6)])
        batched = trainer.evaluate(seeds)['rewards']
    assert np.array_equal(rewards, ref)  # bit for bit
    assert np.allclose(rewards, batched, rtol=0, atol=1e-5)  # float32 batch rounding only
    assert summary['in_process']['per_scene']['identical']
    assert summary['completed'] == 6 and summary['lost'] == 0
    assert summary['mean_reward'] == np.mean(rewards)
    lo, hi = summary['mean_reward_wilson95']
    assert 0 <= lo <= summary['mean_reward'] <= hi <= 1
    assert summary['deployed_trials_per_s'] > 0
    assert (out / 'video.mp4').stat().st_size > 1000
    assert (out / 'contact_sheet.png').stat().st_size > 1000
    from latent_policy_common.bags import bag_summary, read_bag
    topics = {t: v['count'] for t, v in bag_summary(out / 'bag')['topics'].items()}
    for t in ('/deploy/camera/image_raw', '/deploy/joint_states', '/diagnostics'):
        assert topics.get(t, 0) > 0, (t, topics)
    assert topics['/deploy/right_arm_controller/joint_trajectory'] == 6, topics
    bagged = [m.msg.reward for m in read_bag(out / 'bag', ['/deploy/scene_outcome'])]
    assert bagged == list(rewards)


def _config(run: Path):
    from em_trainer.em import EMConfig
    return EMConfig.from_dict(json.loads((run / 'config.json').read_text()))


def test_simulator_killed_mid_trial_is_a_lost_trial(node_env, ros_domain_id, ros_client,
                                                    tiny_policy, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory

    from lp_testing import clean_fastdds_shm
    run, models = tiny_policy
    out = tmp_path / 'deploy'
    sent = []
    ros_client.node.create_subscription(
        JointTrajectory, '/deploy/right_arm_controller/joint_trajectory', sent.append,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    proc = _deploy(node_env, ros_domain_id, out, run, models, '--trials', '3', '--realtime',
                   '--timeout', '12', '--video-trials', '0', '--no-compare')
    try:
        # The first trial's trajectory went to the controller: its 7.9 s motion is under way.
        assert ros_client.spin_until(lambda: sent, 180.0), proc.stdout.read()
        time.sleep(1.0)
        sim_pid = json.loads((out / 'graph.json').read_text())['nodes']['yumi_sim']
        os.kill(sim_pid, signal.SIGKILL)
        text, _ = proc.communicate(timeout=90)  # no hang: bounded by the pick's timeout
    finally:
        if proc.poll() is None:
            proc.kill()
        clean_fastdds_shm()
    assert proc.returncode == 1, text
    assert 'trial 1/3' in text and 'LOST (TIMEOUT' in text, text
    assert 'yumi_sim (exit -9) exited; the remaining 2 trials are not run' in text, text
    trial = json.loads((out / 'trials' / '0000.json').read_text())
    assert trial['status_name'] == 'TIMEOUT' and 'scene outcome' in trial['message']
    assert trial['latency_s']['total'] <= 12 + 1.0  # the pick's own timeout
    summary = json.loads((out / 'summary.json').read_text())
    assert (summary['completed'], summary['lost'], summary['planned_trials']) == (0, 1, 3)
