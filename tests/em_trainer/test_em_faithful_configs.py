"""Named EM configurations one change at a time (faithful EM), and the trajectory-space
baseline's kinds: 'white' (v1, the 553 velocities) and 'rbf<K>' (K radial-basis weights per
joint, smooth correlated noise in trajectory space)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from em_trainer.actions import (
    TrajectoryActionSpace,
    basis_of_kind,
    displacement_matched_std,
    kind_of_basis,
    rbf_basis,
)
from em_trainer.cli import make_config
from em_trainer.em import (
    EM_CONFIGS,
    INIT_STD_TRAJECTORY,
    EMConfig,
    em_config_overrides,
    m_step_updates,
    trajectory_init_std,
)
from em_trainer.runs import RunFolder, run_training
from em_trainer.synthetic import SyntheticEnvironment
from latent_policy_common import contracts

BATCHES = (16, 48, 64)  # the tiny, study/quick and paper batch sizes
pytestmark = pytest.mark.usefixtures('one_torch_thread_module')


def _diff(name: str, batch: int, method: str = 'latent') -> dict:
    """Fields of ``name``'s EMConfig that differ from the tuned one's (tuned value, new)."""
    a = make_config(method, 0, 25, batch, 0.3).to_dict()
    b = make_config(method, 0, 25, batch, 0.3, em_config=name).to_dict()
    return {k: (a[k], b[k]) for k in a if a[k] != b[k]}


@pytest.mark.parametrize('batch', BATCHES)
def test_each_one_change_config_changes_only_its_own_fields(batch):
    assert _diff('kl_weight_1', batch) == {'kl_coef': (0.5, 1.0)}
    assert _diff('raw_advantage', batch) == {'normalize_advantages': (True, False)}
    assert _diff('no_trust_region', batch) == {'e_kl_limit': (1.0, None)}
    batch_m = _diff('batch_m_step', batch)
    assert set(batch_m) == {'m_buffer_size', 'm_epochs'}
    assert batch_m['m_buffer_size'] == (512, batch)
    # 'paper_same_m_updates' is the four changes together; 'paper' (v1) differs from it only
    # in the M-step's epochs
    together = {}
    for name in ('kl_weight_1', 'raw_advantage', 'no_trust_region', 'batch_m_step'):
        together.update(_diff(name, batch))
    assert _diff('paper_same_m_updates', batch) == together
    paper = _diff('paper', batch)
    assert {k: v for k, v in paper.items() if k != 'm_epochs'} == {
        k: v for k, v in together.items() if k != 'm_epochs'}
    assert 'm_epochs' not in paper


@pytest.mark.parametrize('batch', BATCHES)
def test_the_m_step_updates_equal_the_defaults_except_in_paper(batch):
    tuned = make_config('latent', 0, 25, batch, 0.3)
    assert m_step_updates(tuned) == 12 * 8 == 96  # 12 epochs of 8 minibatches of 64 from 512
    for name in EM_CONFIGS:
        cfg = make_config('latent', 0, 25, batch, 0.3, em_config=name)
        if name == 'fast':  # a speed option (8 M-step epochs), not a faithful configuration
            assert m_step_updates(cfg) == 8 * 8
        elif name == 'paper':  # v1's faithful EM: 12 epochs of one (partial) minibatch
            assert m_step_updates(cfg) == 12
        else:
            assert m_step_updates(cfg) == m_step_updates(tuned), name


class _LinearPolicy(torch.nn.Module):
    """The smallest policy m_step can train (the count of its Adam steps does not depend on
    the network)."""

    def __init__(self):
        super().__init__()
        self.mean = torch.nn.Linear(3, 3)
        self.log_std = torch.nn.Parameter(torch.zeros(3))

    def scale(self, images):
        return images.to(torch.float32).mean(dim=(1, 2))

    def forward_scaled(self, x):
        return self.mean(x), self.log_std.expand(x.shape[0], 3)


def test_m_step_updates_counts_the_adam_steps_of_a_full_buffer():
    # the count is that of the M-step itself: one optimizer.step per minibatch per epoch
    from em_trainer.em import m_step
    for buffer, minibatch, epochs in ((48, 64, 96), (512, 64, 12), (100, 64, 3)):
        cfg = EMConfig(batch_size=16, m_buffer_size=buffer, m_minibatch=minibatch,
                       m_epochs=epochs)
        pi = _LinearPolicy()
        opt = torch.optim.Adam(pi.parameters(), lr=1e-3)
        steps = []
        step = opt.step
        opt.step = lambda *a, **k: (steps.append(1), step(*a, **k))[1]
        images = torch.zeros((buffer, 2, 2, 3), dtype=torch.uint8)
        q = torch.zeros((buffer, 3))
        m_step(pi, opt, images, q, q, cfg, torch.Generator().manual_seed(0))
        assert len(steps) == m_step_updates(cfg)


def test_v1_configs_are_unchanged():
    # 'paper' and 'tuned' are v1's overrides; the white baseline's config is v1's with
    # trajectory_basis 0 (so results/study reproduces)
    assert em_config_overrides('paper', 48) == {'kl_coef': 1.0, 'normalize_advantages': False,
                                                'e_kl_limit': None, 'm_buffer_size': 48}
    assert em_config_overrides('', 48) == em_config_overrides('tuned', 48) == {}
    assert em_config_overrides('tuned', 600) == {'m_buffer_size': 600}
    white = make_config('trajectory_space', 3, 250, 48, 0.3).to_dict()
    v1 = {**EMConfig(seed=3, iterations=250, batch_size=48, reward_target=0.3).to_dict(),
          'method': 'trajectory_space', 'init_std': 0.5, 'trajectory_basis': 0}
    assert white == v1


def test_unknown_configs_and_kinds_are_refused():
    for bad in ('nope', 'white', 'rbf', 'rbf1', 'rbf80', 'rbf08', 'rbf-3', 'rbf\u0663'):
        with pytest.raises(ValueError, match='unknown em_config'):
            em_config_overrides(bad, 48)
    with pytest.raises(ValueError, match='trajectory_space'):
        make_config('latent', 0, 5, 48, 0.3, em_config='rbf8')
    with pytest.raises(ValueError, match='unknown method'):
        make_config('random_search', 0, 5, 48, 0.3)
    assert [basis_of_kind(k) for k in ('white', 'rbf2', 'rbf8', 'rbf79')] == [0, 2, 8, 79]
    assert kind_of_basis(0) == 'white' and kind_of_basis(8) == 'rbf8'


def test_rbf_basis_gives_smooth_noise_with_the_white_displacement_spread():
    phi = rbf_basis(8)
    assert phi.shape == (79, 8)
    np.testing.assert_allclose(np.linalg.norm(phi, axis=1), 1.0)  # each velocity: std = w std
    # neighbouring steps are strongly correlated (white noise: 0), steps far apart are not
    cov = phi @ phi.T
    assert cov[40, 41] > 0.99 and cov[40, 44] > 0.8 and abs(cov[0, 78]) < 1e-3
    # the initial weight std gives each joint's displacement the white baseline's spread
    sigma = displacement_matched_std(8, INIT_STD_TRAJECTORY)
    assert trajectory_init_std(8) == sigma and trajectory_init_std(0) == INIT_STD_TRAJECTORY
    white_sd = INIT_STD_TRAJECTORY * np.sqrt(79) * contracts.DT
    rng = np.random.default_rng(0)
    w = rng.standard_normal((20000, 7 * 8)) * sigma
    _, traj = TrajectoryActionSpace(8).to_trajectories(w)
    disp = traj.sum(axis=2) * contracts.DT
    assert disp.std(axis=0) == pytest.approx(np.full(7, white_sd), rel=0.03)


def test_rbf_action_space_maps_weights_through_the_basis_and_clips():
    space = TrajectoryActionSpace(4)
    assert space.dim == 28
    u = np.zeros((2, 28), np.float32)
    u[0, 1 * 4 + 2] = 0.3  # joint 1, basis function 2
    u[1] = 100.0
    alpha, traj = space.to_trajectories(u)
    assert alpha.shape == (2, 0) and traj.shape == (2, 7, 79)
    np.testing.assert_allclose(traj[0, 1], 0.3 * rbf_basis(4)[:, 2], rtol=1e-5, atol=1e-7)
    assert not traj[0, [0, 2, 3, 4, 5, 6]].any()
    np.testing.assert_allclose(traj[1, :, 40], contracts.JOINT_VELOCITY_LIMIT, rtol=1e-6)


def test_the_rbf_baseline_trains_with_basis_weight_policies(tmp_path):
    env = SyntheticEnvironment(3, contracts.PRIOR_UNIFORM, image_size=32, position_sigma=0.1)
    cfg = make_config('trajectory_space', 7, 2, 16, 0.3, em_config='rbf6',
                      overrides={'m_buffer_size': 32, 'e_epochs': 3, 'm_epochs': 2,
                                 'value_epochs': 3})
    batches = []
    res = run_training(env, cfg, tmp_path, on_episodes=batches.append)
    assert res['method'] == 'trajectory_space' and res['episodes'] == [16, 32]
    state = torch.load(RunFolder(tmp_path).checkpoints()[-1][1], weights_only=True)
    assert state['q']['head.log_std'].shape == (42,)  # 7 joints x 6 weights
    # every executed trajectory lies in the span of the basis (after the clip, which the
    # small initial std does not reach)
    phi = rbf_basis(6)
    traj = batches[0].trajectories.astype(np.float64)
    w, *_ = np.linalg.lstsq(phi, traj.reshape(-1, 79).T, rcond=None)
    np.testing.assert_allclose(phi @ w, traj.reshape(-1, 79).T, atol=1e-5)
    assert json.loads((tmp_path / 'config.json').read_text())['trajectory_basis'] == 6


def test_a_run_folder_written_before_trajectory_basis_resumes(tmp_path):
    # results/study's run folders have no trajectory_basis: it counts as the default 0
    env = SyntheticEnvironment(3, contracts.PRIOR_UNIFORM, image_size=32, position_sigma=0.1)
    cfg = make_config('trajectory_space', 7, 1, 16, 0.3,
                      overrides={'m_buffer_size': 32, 'e_epochs': 2, 'm_epochs': 1,
                                 'value_epochs': 2})
    run_training(env, cfg, tmp_path)
    stored = json.loads((tmp_path / 'config.json').read_text())
    del stored['trajectory_basis']
    (tmp_path / 'config.json').write_text(json.dumps(stored))
    res = run_training(env, EMConfig.from_dict({**cfg.to_dict(), 'iterations': 2}), tmp_path)
    assert res['iterations_completed'] == 2
    with pytest.raises(ValueError, match='different config'):
        run_training(env, make_config('trajectory_space', 7, 3, 16, 0.3, em_config='rbf6'),
                     tmp_path)
