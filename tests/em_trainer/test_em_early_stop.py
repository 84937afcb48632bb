"""Early stopping of the M-step (EMConfig.m_holdout, issue 24): off by default (the tuned path
unchanged, checked by test_em_configs / test_em_losses), and when on it trains on the rest of
the buffer only, stops once the held-out loss stops improving and keeps its best epoch."""
from __future__ import annotations

import pytest
import torch

from em_trainer.em import EMConfig, m_step, m_step_loss
from em_trainer.policies import ImagePolicy


@pytest.fixture(scope='module', autouse=True)
def _one_thread(one_torch_thread_module):
    yield


def _data(n=60):
    images = torch.randint(0, 256, (n, 32, 32, 3), dtype=torch.uint8,
                           generator=torch.Generator().manual_seed(3))
    q_mean = torch.randn(n, 3, generator=torch.Generator().manual_seed(4))
    return images, q_mean, torch.full((n, 3), -0.4)


def _loss(pi, images, q_mean, q_log_std):
    with torch.no_grad():
        pm, ps = pi(images)
        return float(m_step_loss(q_mean, q_log_std, pm, ps))


def test_config_checks():
    for bad in ({'m_holdout': -0.1}, {'m_holdout': 1.0}, {'m_patience': 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            EMConfig(**bad)


def test_diverging_m_step_stops_and_keeps_its_best_epoch():
    images, q_mean, q_log_std = _data()
    cfg = EMConfig(batch_size=16, m_epochs=20, m_minibatch=16, m_buffer_size=60,
                   m_holdout=0.25, m_patience=2, image_size=32)
    torch.manual_seed(5)
    pi = ImagePolicy(3, init_log_std=-0.35)
    start = _loss(pi, images, q_mean, q_log_std)
    opt = torch.optim.SGD(pi.parameters(), lr=50.0)  # diverges after the first steps
    info = m_step(pi, opt, images, q_mean, q_log_std, cfg, torch.Generator().manual_seed(6))
    assert info['m_epochs_done'] < cfg.m_epochs
    # the weights are the best held-out epoch's (or the start's when none improved): never
    # the diverged last epoch's
    assert _loss(pi, images, q_mean, q_log_std) <= start * 1.5


def test_a_learning_m_step_runs_its_epochs_and_leaves_the_held_out_part_untrained():
    images, q_mean, q_log_std = _data()
    cfg = EMConfig(batch_size=16, m_epochs=4, m_minibatch=16, m_buffer_size=60,
                   m_holdout=0.25, m_patience=10, image_size=32)
    torch.manual_seed(5)
    pi = ImagePolicy(3, init_log_std=-0.35)
    opt = torch.optim.Adam(pi.parameters(), lr=3e-3)
    seen = []
    forward = pi.forward_scaled

    def spy(x):
        if torch.is_grad_enabled():
            seen.append(x.shape[0])
        return forward(x)
    pi.forward_scaled = spy
    info = m_step(pi, opt, images, q_mean, q_log_std, cfg, torch.Generator().manual_seed(6))
    assert info['m_epochs_done'] == 4
    assert sum(seen) == 4 * 45  # 15 of the 60 held out: 45 per epoch in the minibatches
    off = EMConfig(batch_size=16, m_epochs=4, m_minibatch=16, m_buffer_size=60, image_size=32)
    seen.clear()
    assert m_step(pi, opt, images, q_mean, q_log_std, off,
                  torch.Generator().manual_seed(6))['m_epochs_done'] == 4
    assert sum(seen) == 4 * 60
