"""Run folders: checkpoints every iteration, exact resume after a stop or a crash, baseline."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from em_trainer.baseline import run_baseline
from em_trainer.em import EMConfig
from em_trainer.runs import RunFolder, run_training
from em_trainer.synthetic import SyntheticEnvironment
from latent_policy_common import contracts

CFG = dict(prior=contracts.PRIOR_UNIFORM, latent_dim=3, seed=7, iterations=5, batch_size=16,
           m_buffer_size=32, e_epochs=5, m_epochs=2, value_epochs=5)


def _env():
    return SyntheticEnvironment(3, contracts.PRIOR_UNIFORM, image_size=32, position_sigma=0.1)


def _no_wall(rows):
    return [{k: v for k, v in r.items() if k != 'wall_s'} for r in rows]


class CrashingEnv:
    """Raises in the execute call of a chosen iteration (a killed run)."""

    def __init__(self, env, crash_on_call):
        self.env, self.calls, self.crash_on_call = env, 0, crash_on_call

    def reset(self, seeds, render):
        return self.env.reset(seeds, render)

    def generate(self, latents):
        return self.env.generate(latents)

    def execute(self, trajectories, task_states):
        self.calls += 1
        if self.calls == self.crash_on_call:
            raise RuntimeError('simulated crash')
        return self.env.execute(trajectories, task_states)


def _final_pi(folder):
    _, path = RunFolder(folder).checkpoints()[-1]
    return torch.load(path, weights_only=True)['pi']


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp('reference')
    result = run_training(_env(), EMConfig(**CFG), folder)
    return folder, result


def test_run_folder_contents(reference):
    folder, result = reference
    assert result['iterations_completed'] == 5 and not result['stopped']
    assert result['episodes'] == [16, 32, 48, 64, 80]
    assert len(result['mean_rewards']) == 5
    assert result['max_average_reward'] == max(result['mean_rewards'])
    rf = RunFolder(folder)
    assert [k for k, _ in rf.checkpoints()] == [3, 4, 5]  # keep_checkpoints=3
    assert len(rf.read_logs()) == 5
    assert json.loads((folder / 'result.json').read_text())['episodes'] == result['episodes']
    assert (folder / 'learning_curve.csv').read_text().count('\n') == 6
    state = torch.load(rf.checkpoints()[-1][1], weights_only=True)
    assert state['iteration'] == 5 and state['episodes'] == 80


def test_resume_after_stop_continues_the_same_curve(reference, tmp_path):
    ref_folder, ref = reference
    calls = []

    def stop_after_two():
        calls.append(1)
        return len(calls) > 2
    first = run_training(_env(), EMConfig(**CFG), tmp_path, should_stop=stop_after_two)
    assert first['stopped'] and first['iterations_completed'] == 2
    seen = []
    resumed = run_training(_env(), EMConfig(**CFG), tmp_path, on_iteration=seen.append)
    assert [log.iteration for log in seen] == [2, 3, 4]  # nothing repeated, nothing lost
    assert resumed['mean_rewards'] == ref['mean_rewards']
    assert _no_wall(RunFolder(tmp_path).read_logs()) == _no_wall(RunFolder(ref_folder).read_logs())
    for a, b in zip(_final_pi(tmp_path).values(), _final_pi(ref_folder).values()):
        assert torch.equal(a, b)


def test_resume_after_crash_mid_iteration(reference, tmp_path):
    _, ref = reference
    with pytest.raises(RuntimeError, match='simulated crash'):
        run_training(CrashingEnv(_env(), crash_on_call=4), EMConfig(**CFG), tmp_path)
    assert [k for k, _ in RunFolder(tmp_path).checkpoints()] == [1, 2, 3]
    resumed = run_training(_env(), EMConfig(**CFG), tmp_path)
    assert resumed['mean_rewards'] == ref['mean_rewards']
    assert resumed['episodes'] == ref['episodes']


def test_resume_with_more_iterations_and_config_mismatch(reference, tmp_path):
    run_training(_env(), EMConfig(**{**CFG, 'iterations': 2}), tmp_path)
    longer = run_training(_env(), EMConfig(**{**CFG, 'iterations': 3}), tmp_path)
    assert longer['mean_rewards'] == reference[1]['mean_rewards'][:3]
    with pytest.raises(ValueError, match='different config'):
        run_training(_env(), EMConfig(**{**CFG, 'seed': 8}), tmp_path)


def test_trajectory_space_baseline_runs_on_the_same_budget(tmp_path):
    batches = []
    result = run_baseline(_env(), EMConfig(**{**CFG, 'iterations': 2}), tmp_path,
                          on_episodes=batches.append)
    assert result['method'] == 'trajectory_space' and result['episodes'] == [16, 32]
    b = batches[0]
    assert b.latent_actions.shape == (16, 0)
    limit = contracts.JOINT_VELOCITY_LIMIT[None, :, None]
    assert np.all(np.abs(b.trajectories) <= limit + 1e-6)
    # the action is the trajectory: 553-dim Gaussians
    state = torch.load(RunFolder(tmp_path).checkpoints()[-1][1], weights_only=True)
    assert state['q']['head.log_std'].shape == (553,)
