"""The ROS-free parts of the deployment: Wilson intervals, policy bundles (export, sha256,
acting exactly as the trainer acts), controller trajectory conversions, node health levels."""
from __future__ import annotations

import json

import numpy as np
import pytest


def test_wilson_interval_known_values():
    from latent_deploy.trials import summarize_trials, wilson_interval
    lo, hi = wilson_interval(0.5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = wilson_interval(0.0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-4)  # never the empty [0, 0]
    with pytest.raises(ValueError):
        wilson_interval(1.5, 3)
    trials = [{'index': i, 'seed': i, 'status': 0, 'status_name': 'OK', 'message': '',
               'reward': r, 'success': r > 0.9} for i, r in enumerate([0.95, 0.2, 0.5])]
    trials.append({'index': 3, 'seed': 3, 'status': 6, 'status_name': 'TIMEOUT',
                   'message': 'no outcome', 'reward': None, 'success': None})
    s = summarize_trials(trials)
    assert (s['completed'], s['lost']) == (3, 1)
    assert s['success_rate'] == pytest.approx(1 / 3) and s['mean_reward'] == pytest.approx(0.55)
    assert s['lost_trials'][0]['status'] == 'TIMEOUT'


def test_bundle_acts_as_the_trainer_and_detects_tampering(tiny_policy, tmp_path):
    import torch

    from em_trainer.em import EMTrainer
    from em_trainer.local_env import LocalEnvironment
    from em_trainer.runs import RunFolder
    from latent_deploy.bundle import BundleError, PolicyBundle, export_bundle
    from yumi_sim_bridge.simulator import YumiSim
    run, models = tiny_policy
    out = export_bundle(run, tmp_path / 'b', models, 'VAE1')
    spec = json.loads((out / 'bundle.json').read_text())
    assert spec['model_id'] == 'VAE1' and spec['source']['iteration'] == 2
    assert set(spec['files']) == {'policy.pt', 'models/VAE1/weights.pt',
                                 'models/VAE1/spec.json'}
    with pytest.raises(BundleError, match='exists'):
        export_bundle(run, out, models, 'VAE1')
    with pytest.raises(BundleError, match='no checkpoint after iteration 7'):
        export_bundle(run, tmp_path / 'c', models, 'VAE1', iteration=7)
    bundle = PolicyBundle(out)
    torch.set_num_threads(1)
    with YumiSim() as sim:
        trainer = EMTrainer(LocalEnvironment(sim, bundle.generator()), bundle.config)
        RunFolder(run).load_latest(trainer)
        images, _ = sim.reset_batch([11, 12])
        for img in images:
            alpha_t, traj_t = trainer.act(images=img[None])
            assert np.array_equal(bundle.act(img), alpha_t[0])
            assert np.array_equal(bundle.generator().generate(alpha_t), traj_t)
        big = sim.render(256, 256)
    assert bundle.act(big).shape == (2,)  # any size of the training aspect ratio
    for bad, why in ((images[0][:, :100], 'aspect'), (images[0][:40, :40], 'smaller'),
                     (images[0][..., 0], r'\(H, W, 3\)')):
        with pytest.raises(ValueError, match=why):
            bundle.act(bad)
    (out / 'policy.pt').write_bytes((out / 'policy.pt').read_bytes() + b'x')
    with pytest.raises(BundleError, match='sha256'):
        PolicyBundle(out)


@pytest.mark.graph  # builds ROS messages
def test_controller_trajectory_round_trip_and_validation():
    from builtin_interfaces.msg import Duration

    from latent_policy_common import conversions as cv
    from yumi_sim_bridge.kinematics import joint_path
    traj = (np.random.default_rng(0).standard_normal((7, 79)) * 0.05).astype(np.float32)
    msg = cv.trajectory_to_controller_msg(traj, joint_path(traj))
    assert len(msg.points) == 79 and msg.points[0].time_from_start.nanosec == 100_000_000
    assert np.allclose(msg.points[-1].positions, joint_path(traj)[-1])
    assert np.array_equal(cv.controller_msg_to_trajectory(msg), traj)
    msg.points[5].time_from_start = Duration(sec=3)
    with pytest.raises(ValueError, match='time_from_start'):
        cv.controller_msg_to_trajectory(msg)
    msg = cv.trajectory_to_controller_msg(traj, joint_path(traj))
    msg.joint_names = msg.joint_names[::-1]
    with pytest.raises(ValueError, match='joint names'):
        cv.controller_msg_to_trajectory(msg)


def test_health_levels():
    from latent_policy_common.health import ERROR, OK, STALE, WARN, Health
    now = [0.0]
    h = Health(window=5.0, clock=lambda: now[0])
    assert h.level('unconfigured')[0] == WARN
    assert h.level('active') == (OK, 'active')
    h.stale_reason = 'no camera image'
    assert h.level('active')[0] == STALE
    h.record_refused('bad encoding')
    assert h.level('active') == (WARN, 'refused: bad encoding')
    h.record_error('peer died')
    assert h.level('active')[0] == ERROR
    now[0] = 6.0
    assert h.level('active')[0] == STALE
    h.transition_error = 'configure failed: no bundle'
    assert h.level('unconfigured')[0] == ERROR
    h.record_served(policy=0.002)
    assert h.values()['requests_served'] == '1' and 'latency_policy_s' in h.values()
