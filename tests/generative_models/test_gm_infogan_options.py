"""The InfoGAN training options beside v1's step (TrainConfig generator_smoothing,
q_optimizer, d_loss_sum, grad_clip, instance_noise, data_scaling, d_steps): each changes
training as documented, and the defaults are v1's step bit for bit (a copy of v1's step is the
reference)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from generative_models import grid, training
from generative_models.architectures import Generator
from generative_models.infogan import InfoGAN, info_nll, infogan_step
from generative_models.registry import load_model
from generative_models.synthetic import make_synthetic_dataset

GAN_SPEC = grid.make_spec('infogan', 2, info_lambda=1.5, model_id='GAN2')


@pytest.fixture(scope='module', autouse=True)
def _one_torch_thread(one_torch_thread_module):
    yield


def _v1_step(model, real, info_lambda, opt_g, opt_d, noise):
    """Study v1's infogan_step, verbatim (main 0a091fd)."""
    n = real.shape[0]
    alpha = torch.rand((n, model.latent_dim), generator=noise, device=real.device,
                       dtype=real.dtype) * 2.0 - 1.0
    ones = torch.ones(n, device=real.device, dtype=real.dtype)
    zeros = torch.zeros_like(ones)
    fake = model.generator(alpha)
    opt_d.zero_grad(set_to_none=True)
    d_real, _ = model.discriminator(real)
    d_fake, q_mean = model.discriminator(fake.detach())
    m_loss = 0.5 * (F.binary_cross_entropy(d_real, ones) + F.binary_cross_entropy(d_fake, zeros))
    (m_loss + info_lambda * info_nll(alpha, q_mean)).backward()
    opt_d.step()
    opt_g.zero_grad(set_to_none=True)
    d_fake, q_mean = model.discriminator(fake)
    g_loss = F.binary_cross_entropy(d_fake, ones)
    i_loss = info_lambda * info_nll(alpha, q_mean)
    (g_loss + i_loss).backward()
    opt_g.step()
    return {'g_loss': g_loss.item(), 'i_loss': i_loss.item(), 'm_loss': m_loss.item()}


def _setup(config=None, seed=0, latent_dim=2):
    """A module and its trainer's optimisers, the same for the same seed."""
    config = config or grid.TrainConfig(epochs=1, lr=5e-4, adam_betas=(0.5, 0.999))
    torch.manual_seed(seed)
    model = InfoGAN(latent_dim)
    trainer = training._InfoGANTrainer(model, GAN_SPEC, config)
    return model, trainer


def _batches(n_batches=4, n=32, seed=3):
    g = torch.Generator().manual_seed(seed)
    return [torch.rand((n, 7, 79), generator=g) * 2 - 1 for _ in range(n_batches)]


def _params(model):
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def test_default_step_is_v1_bit_for_bit():
    ref_model, ref_tr = _setup()
    model, tr = _setup()
    model.train(), ref_model.train()
    noise_a, noise_b = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    for real in _batches():
        want = _v1_step(ref_model, real, 1.5, ref_tr.opt_g, ref_tr.opt_d, noise_a)
        got = infogan_step(model, real, 1.5, tr.opt_g, tr.opt_d, noise_b, **tr.options)
        assert {k: got[k] for k in want} == want
    a, b = _params(ref_model), _params(model)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert torch.equal(noise_a.get_state(), noise_b.get_state())  # no extra draws


def test_generator_q_optimizer_keeps_the_information_term_out_of_d():
    """q_optimizer='generator' (the authors'): D's body is trained by the D loss alone, so
    lambda does not change it; in v1 it does.  Q's head is trained by G's optimiser.  (One
    step: after it, lambda has changed the generator, hence the next step's fakes.)"""
    def body_after(q_optimizer, info_lambda):
        cfg = grid.TrainConfig(epochs=1, lr=5e-4, q_optimizer=q_optimizer)
        model, tr = _setup(cfg)
        model.train()
        noise = torch.Generator().manual_seed(1)
        for real in _batches(1):
            infogan_step(model, real, info_lambda, tr.opt_g, tr.opt_d, noise, **tr.options)
        return model, tr, _params(model.discriminator.shared)

    m0, tr, small = body_after('generator', 0.1)
    _, _, large = body_after('generator', 100.0)
    assert all(torch.equal(small[k], large[k]) for k in small)
    g_ids = {id(p) for grp in tr.opt_g.param_groups for p in grp['params']}
    d_ids = {id(p) for grp in tr.opt_d.param_groups for p in grp['params']}
    disc = m0.discriminator
    assert {id(p) for p in disc.q_head.parameters()} <= g_ids
    assert not {id(p) for p in disc.q_head.parameters()} & d_ids
    assert {id(p) for p in disc.shared.parameters()} <= d_ids
    _, _, v1_small = body_after('discriminator', 0.1)
    _, _, v1_large = body_after('discriminator', 100.0)
    assert any(not torch.equal(v1_small[k], v1_large[k]) for k in v1_small)
    with pytest.raises(ValueError, match='q_optimizer'):
        grid.TrainConfig(epochs=1, lr=1e-3, q_optimizer='both')


def test_d_loss_sum_doubles_the_logged_m_loss():
    out = {}
    for d_sum in (False, True):
        model, tr = _setup(grid.TrainConfig(epochs=1, lr=5e-4, d_loss_sum=d_sum))
        model.train()
        out[d_sum] = infogan_step(model, _batches(1)[0], 1.5, tr.opt_g, tr.opt_d,
                                  torch.Generator().manual_seed(1), **tr.options)
    assert out[True]['m_loss'] == 2.0 * out[False]['m_loss']


def test_grad_clip_bounds_the_generator_gradient():
    cfg = grid.TrainConfig(epochs=1, lr=5e-4, grad_clip=1e-3)
    model, tr = _setup(cfg)
    model.train()
    infogan_step(model, _batches(1)[0], 1.5, tr.opt_g, tr.opt_d,
                 torch.Generator().manual_seed(1), **tr.options)
    norm = torch.linalg.vector_norm(torch.stack(
        [p.grad.norm() for p in model.generator.parameters()]))
    assert 0 < norm <= 1e-3 * (1 + 1e-4)
    with pytest.raises(ValueError, match='grad_clip'):
        grid.TrainConfig(epochs=1, lr=1e-3, grad_clip=-1.0)


def test_instance_noise_draws_noise_and_changes_d_inputs():
    def run(sigma):
        model, tr = _setup(grid.TrainConfig(epochs=1, lr=5e-4, instance_noise=sigma))
        model.train()
        noise = torch.Generator().manual_seed(1)
        out = infogan_step(model, _batches(1)[0], 1.5, tr.opt_g, tr.opt_d, noise, **tr.options)
        return out, noise.get_state()
    (plain, s0), (noisy, s1) = run(0.0), run(0.5)
    assert not torch.equal(s0, s1) and plain['m_loss'] != noisy['m_loss']


def test_d_steps_makes_that_many_d_steps_per_g_step():
    ds = make_synthetic_dataset(8 * 32, seed=7)
    cfg = grid.TrainConfig(epochs=1, lr=5e-4, batch_size=32, d_steps=2)
    model, tr = _setup(cfg)
    data = torch.from_numpy(ds.trajectories).float()
    tr.run_epoch(data, training._batches(data.shape[0], 32, torch.Generator().manual_seed(0)),
                 torch.Generator().manual_seed(1))
    g_step = next(iter(tr.opt_g.state.values()))['step']
    d_step = next(iter(tr.opt_d.state.values()))['step']
    assert (int(g_step), int(d_step)) == (4, 8)


def _moving_average(x, window):
    """Centred moving average along the last axis, edges replicated (numpy reference)."""
    half = window // 2
    padded = np.concatenate([np.repeat(x[..., :1], half, -1), x,
                             np.repeat(x[..., -1:], half, -1)], -1)
    kernel = np.ones(window) / window
    return np.apply_along_axis(lambda v: np.convolve(v, kernel, mode='valid'), -1, padded)


def test_generator_smoothing_is_a_moving_average_in_train_and_eval_mode():
    torch.manual_seed(0)
    g = Generator(3)
    alpha = torch.rand(16, 3) * 2 - 1
    g.eval()
    with torch.no_grad():
        raw = g(alpha).numpy()
        g.set_smoothing(5)
        smooth = g(alpha).numpy()
    np.testing.assert_allclose(smooth, _moving_average(raw, 5), rtol=1e-5, atol=1e-6)
    assert g.state_dict().keys() == Generator(3).state_dict().keys()
    rough = lambda y: np.abs(np.diff(y, 2, axis=-1)).mean()  # noqa: E731
    assert rough(smooth) < 0.5 * rough(raw)
    for bad in (2, -1, 81):
        with pytest.raises(ValueError, match='smoothing'):
            g.set_smoothing(bad)
    with pytest.raises(ValueError, match='generator_smoothing'):
        grid.TrainConfig(epochs=1, lr=1e-3, generator_smoothing=4)


def test_smoothed_infogan_samples_smoothed_after_loading(tmp_path):
    """The window is part of the model: spec.json records it, load_model applies it, and the
    average is taken on the raw (unscaled) trajectories, the scaler's constant elements kept."""
    ds = make_synthetic_dataset(128, seed=7)
    cfg = grid.TrainConfig(epochs=1, lr=5e-4, batch_size=64, generator_smoothing=5)
    spec = training.train(GAN_SPEC, ds, tmp_path / 'm', cfg, seed=1, device='cpu')
    assert spec['train_config']['generator_smoothing'] == 5
    m = load_model(tmp_path / 'm')
    assert m.module.generator.smoothing == 5
    lat = m.sample_prior(8, seed=0)
    smooth = m.generate(lat).astype(np.float64)
    m.module.generator.set_smoothing(0)
    raw = m.generate(lat).astype(np.float64)
    constant = m.scaler.inverse_half_range == 0
    assert constant.any()
    want = np.where(constant, m.scaler.center, _moving_average(raw, 5))
    np.testing.assert_allclose(smooth, want, rtol=1e-4, atol=1e-5)


def test_sample_smoothing_trains_as_v1_and_smooths_only_the_loaded_model(tmp_path):
    """TrainConfig.sample_smoothing (study v2) is not trained through: the weights equal an
    unsmoothed run's bit for bit, and only the loaded model's samples are averaged (raw space,
    constant elements kept)."""
    ds = make_synthetic_dataset(128, seed=7)
    base = grid.TrainConfig(epochs=2, lr=5e-4, batch_size=64)
    training.train(GAN_SPEC, ds, tmp_path / 'raw', base, seed=1, device='cpu')
    spec = training.train(GAN_SPEC, ds, tmp_path / 'smooth', base.replace(sample_smoothing=21),
                          seed=1, device='cpu')
    assert spec['train_config']['sample_smoothing'] == 21
    raw_m, smooth_m = load_model(tmp_path / 'raw'), load_model(tmp_path / 'smooth')
    for k, v in raw_m.module.state_dict().items():
        assert torch.equal(v, smooth_m.module.state_dict()[k]), k
    assert raw_m.module.generator.smoothing == 0 and smooth_m.module.generator.smoothing == 21
    lat = raw_m.sample_prior(8, seed=0)
    raw = raw_m.generate(lat).astype(np.float64)
    constant = raw_m.scaler.inverse_half_range == 0
    want = np.where(constant, raw_m.scaler.center, _moving_average(raw, 21))
    np.testing.assert_allclose(smooth_m.generate(lat), want, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match='exclude'):
        base.replace(generator_smoothing=5, sample_smoothing=21)
    with pytest.raises(ValueError, match='sample_smoothing'):
        base.replace(sample_smoothing=20)


def test_study_v2_train_config_is_study_with_sample_smoothing():
    for fam in (grid.FAMILY_VAE, grid.FAMILY_INFOGAN):
        v1, v2 = grid.profile_config('study', fam), grid.profile_config('study_v2', fam)
        want = 21 if fam == grid.FAMILY_INFOGAN else 0
        assert v2 == v1.replace(sample_smoothing=want)
    assert grid.grid('study_v2') == grid.grid('study')
