"""Training of the beta-VAEs and InfoGANs and the train_generative_model CLI.

``train(spec, dataset, out_dir, ...)`` trains one model into its folder (models/<id>/):
a CSV log row per epoch, a resumable checkpoint every ``checkpoint_every`` epochs and at the end
(written atomically; model and optimizer states, beta schedule, RNG states, log history), then
the finished model (registry.save_model).  Calling it again on the same folder resumes from the
last checkpoint without repeating its epochs; the result is bit-identical on CPU to an
uninterrupted run with the same seed.

Randomness: the seed is split (``latent_policy_common.seeding``, stream gm_training) into the
weight initialisation (torch's global RNG, consumed only while building the module), the
mini-batch order (a CPU torch.Generator) and the training noise (VAE reparameterisation /
InfoGAN prior samples; a torch.Generator on the training device).
Nothing else draws random numbers.
"""
from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass, field
import json
import logging
import os
from pathlib import Path
import platform
import sys
import time
from typing import Any, Callable

import numpy as np
import torch
from tqdm import tqdm

from generative_models import grid as grid_mod
from generative_models.grid import FAMILY_INFOGAN, FAMILY_VAE, ModelSpec, TrainConfig
from generative_models.infogan import InfoGAN, MinMaxScaler, infogan_step
from generative_models.model import build_module, resolve_device
from generative_models.registry import (
    CHECKPOINT_FILE,
    LOG_FILE,
    SPEC_FILE,
    WEIGHTS_FILE,
    CheckpointError,
    save_model,
    torch_save_atomic,
)
from generative_models.vae import BetaSchedule, BetaVAE, reconstruction_loss, vae_loss
from latent_policy_common import contracts
from latent_policy_common.dataset import Dataset, load_dataset, trajectories_sha256
from latent_policy_common.files import package_versions
from latent_policy_common.seeding import seed_words

logger = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 'generative_models.checkpoint/1'
LOG_COLUMNS = {
    FAMILY_VAE: ('epoch', 'loss', 'recon', 'kl', 'beta', 'beta_frozen', 'seconds'),
    FAMILY_INFOGAN: ('epoch', 'g_loss', 'i_loss', 'm_loss', 'd_real', 'd_fake', 'seconds'),
}
# TrainConfig fields that may change between an interrupted run and its resumption.
_RESUMABLE_CHANGES = ('epochs', 'checkpoint_every')
# TrainConfig fields added after checkpoints were written: a checkpoint without one was
# written with this value.
_ADDED_CONFIG_DEFAULTS = {'generator_dropout': 0.0, 'generator_smoothing': 0,
                          'sample_smoothing': 0,
                          'q_optimizer': 'discriminator', 'd_loss_sum': False,
                          'grad_clip': 0.0, 'instance_noise': 0.0, 'data_scaling': 'element',
                          'd_steps': 1}


def _seeds(seed: int) -> tuple[int, int, int]:
    """Independent sub-seeds (init, batch order, noise) of one training seed."""
    a, b, c = seed_words(seed, 'gm_training', n=3)
    return int(a), int(b), int(c)


def _batches(n: int, batch_size: int, order: torch.Generator) -> list[torch.Tensor]:
    """A shuffled epoch of index batches; a trailing batch of one is dropped (BatchNorm)."""
    perm = torch.randperm(n, generator=order)
    out = list(torch.split(perm, batch_size))
    if len(out) > 1 and out[-1].numel() < 2:
        out.pop()
    return out


class _VAETrainer:
    """beta-VAE epochs (eq. 7) with the beta schedule of Section 6.2."""

    family = FAMILY_VAE

    def __init__(self, module: BetaVAE, spec: ModelSpec, config: TrainConfig):
        self.module = module
        self.opt = torch.optim.Adam(module.parameters(), lr=config.lr, betas=config.adam_betas)
        self.schedule = BetaSchedule(spec.kl_threshold, config.beta_start, config.beta_growth)

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {'adam': self.opt}

    def run_epoch(self, data: torch.Tensor, batches, noise: torch.Generator) -> dict[str, float]:
        self.module.train()
        beta = self.schedule.beta
        sums = {'loss': 0.0, 'recon': 0.0, 'kl': 0.0}
        for idx in batches:
            terms = vae_loss(self.module, data[idx.to(data.device)], beta, noise)
            self.opt.zero_grad(set_to_none=True)
            terms['loss'].backward()
            self.opt.step()
            for k in sums:
                sums[k] += terms[k].item() * idx.numel()
        n = sum(idx.numel() for idx in batches)
        row = {k: v / n for k, v in sums.items()}
        row['beta'] = beta  # the beta this epoch was trained with
        return row

    def after_epoch(self, row: dict[str, float], epoch: int) -> None:
        self.schedule.update(row['kl'], epoch)
        row['beta_frozen'] = int(self.schedule.frozen)

    def state(self) -> dict[str, Any]:
        return {'beta_schedule': self.schedule.state_dict()}

    def load_state(self, d: dict[str, Any]) -> None:
        self.schedule = BetaSchedule.from_state_dict(d['beta_schedule'])

    @torch.no_grad()
    def final(self, history: list[dict], data: torch.Tensor) -> dict[str, Any]:
        """Table 1's columns at the last epoch, plus an eval-mode reconstruction error."""
        last = history[-1]
        self.module.eval()
        rec = 0.0
        for i in range(0, data.shape[0], 4096):
            x = data[i:i + 4096]
            mean, _ = self.module.encoder(x)
            rec += reconstruction_loss(self.module.generator(mean), x).item() * x.shape[0]
        s = self.schedule
        return {'beta': s.beta, 'beta_frozen': s.frozen, 'beta_frozen_epoch': s.frozen_epoch,
                'final_losses': {'kl': last['kl'], 'recon': last['recon'],
                                 'loss': last['loss'],
                                 'recon_eval_mean_posterior': rec / data.shape[0]}}


class _InfoGANTrainer:
    """InfoGAN epochs (eq. 9) on data scaled to [-1, 1]."""

    family = FAMILY_INFOGAN

    def __init__(self, module: InfoGAN, spec: ModelSpec, config: TrainConfig):
        self.module = module
        self.info_lambda = float(spec.info_lambda)
        module.generator.set_dropout(config.generator_dropout)
        self.options = {'q_optimizer': config.q_optimizer, 'd_loss_sum': config.d_loss_sum,
                        'grad_clip': config.grad_clip, 'instance_noise': config.instance_noise}
        self.d_steps = config.d_steps
        disc = module.discriminator
        if config.q_optimizer == 'discriminator':  # study v1
            g_params = list(module.generator.parameters())
            d_params = list(disc.parameters())
        else:  # the authors': G_params = Gnet + Qnet, D_params = Snet + Dnet
            g_params = list(module.generator.parameters()) + list(disc.q_head.parameters())
            d_params = list(disc.shared.parameters()) + list(disc.d_head.parameters())
        self.opt_g = torch.optim.Adam(g_params, lr=config.lr, betas=config.adam_betas)
        self.opt_d = torch.optim.Adam(d_params, lr=config.lr, betas=config.adam_betas)

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {'adam_g': self.opt_g, 'adam_d': self.opt_d}

    def run_epoch(self, data: torch.Tensor, batches, noise: torch.Generator) -> dict[str, float]:
        self.module.train()
        sums: dict[str, float] = {}
        if self.d_steps > 1:  # d_steps real batches per G step; a short remainder is dropped
            k = self.d_steps
            groups = [tuple(batches[i:i + k]) for i in range(0, len(batches) - k + 1, k)]
        else:
            groups = [(idx,) for idx in batches]
        for group in groups:
            real = tuple(data[idx.to(data.device)] for idx in group)
            out = infogan_step(self.module, real if self.d_steps > 1 else real[0],
                               self.info_lambda, self.opt_g, self.opt_d, noise, **self.options)
            w = group[-1].numel()
            for key, v in out.items():
                sums[key] = sums.get(key, 0.0) + v * w
        n = sum(group[-1].numel() for group in groups)
        return {k: v / n for k, v in sums.items()}

    def after_epoch(self, row: dict[str, float], epoch: int) -> None:
        pass

    def state(self) -> dict[str, Any]:
        return {}

    def load_state(self, d: dict[str, Any]) -> None:
        pass

    def final(self, history: list[dict], data: torch.Tensor) -> dict[str, Any]:
        """Table 2's columns at the last epoch."""
        last = history[-1]
        return {'final_losses': {k: last[k] for k in ('g_loss', 'i_loss', 'm_loss',
                                                      'd_real', 'd_fake')}}


_TRAINERS = {FAMILY_VAE: _VAETrainer, FAMILY_INFOGAN: _InfoGANTrainer}


def _write_log(path: Path, columns: tuple[str, ...], history: list[dict]) -> None:
    tmp = path.with_name(f'.{path.name}.tmp')
    with open(tmp, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction='ignore')
        w.writeheader()
        w.writerows(history)
    os.replace(tmp, path)


def _append_log(path: Path, columns: tuple[str, ...], row: dict) -> None:
    with open(path, 'a', newline='') as f:
        csv.DictWriter(f, fieldnames=columns, extrasaction='ignore').writerow(row)


def _as_dataset(dataset: str | os.PathLike | Dataset) -> tuple[Dataset, str | None]:
    if isinstance(dataset, Dataset):
        return dataset, None
    return load_dataset(dataset), str(dataset)


def _check_resume(ckpt: dict, identity: dict, path: Path) -> None:
    for key, want in identity.items():
        have = ckpt.get(key)
        if key == 'config':
            have = {k: v for k, v in {**_ADDED_CONFIG_DEFAULTS, **(have or {})}.items()
                    if k not in _RESUMABLE_CHANGES}
            want = {k: v for k, v in want.items() if k not in _RESUMABLE_CHANGES}
        if have != want:
            raise CheckpointError(
                f'{path} was written for another training ({key}: {have!r:.200} != '
                f'{want!r:.200}); use another output folder or overwrite=True (--overwrite)')


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """A training checkpoint (weights_only=True); CheckpointError if corrupt or foreign."""
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location='cpu', weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f'checkpoint {path} is missing') from None
    except Exception as e:
        raise CheckpointError(f'checkpoint {path} is corrupt: {e}') from e
    if not isinstance(ckpt, dict) or ckpt.get('format') != CHECKPOINT_FORMAT:
        raise CheckpointError(f'{path} is not a {CHECKPOINT_FORMAT} checkpoint')
    return ckpt


def train(spec: ModelSpec, dataset: str | os.PathLike | Dataset, out_dir: str | os.PathLike,
          config: TrainConfig | None = None, profile: str = 'quick', seed: int = 0,
          device: str | torch.device = 'auto', threads: int | None = None,
          progress: bool = False, overwrite: bool = False,
          callback: Callable[[int, dict], None] | None = None) -> dict[str, Any]:
    """Train ``spec`` on ``dataset`` (a data set folder or a Dataset) into ``out_dir``.

    ``config`` defaults to the profile's TrainConfig for the family.  An existing checkpoint of
    the same training (spec, seed, data set, config apart from epochs / checkpoint_every) is
    resumed; a finished model with as many epochs is returned as is; anything else in
    ``out_dir`` raises unless ``overwrite``.  ``callback(epoch, row)`` runs after every epoch
    (1-based epoch count; an exception there aborts training like an interruption would).
    Returns the model's spec dict (also written to out_dir/spec.json).
    """
    if not isinstance(spec, ModelSpec):
        raise ValueError(f'spec must be a ModelSpec, got {type(spec).__name__}')
    config = config or grid_mod.profile_config(profile, spec.family)
    if threads is not None:
        if int(threads) != threads or threads < 1:
            raise ValueError(f'threads must be a positive integer, got {threads!r}')
        torch.set_num_threads(int(threads))
    run = _set_up(spec, dataset, Path(out_dir), config, seed, resolve_device(device))
    if overwrite:
        for name in (SPEC_FILE, WEIGHTS_FILE, LOG_FILE, CHECKPOINT_FILE):
            if (run.out_dir / name).exists():
                (run.out_dir / name).unlink()
    if _resume(run):
        logger.info('%s: already trained for %d epochs in %s', spec.model_id, run.start,
                    run.out_dir)
        return json.loads((run.out_dir / SPEC_FILE).read_text())
    run.out_dir.mkdir(parents=True, exist_ok=True)
    _write_log(run.log_path, run.columns, run.history)
    _train_epochs(run, progress, callback)
    if not run.history:
        raise ValueError('no epochs were trained')
    return _save_final(run)


@dataclass
class _Run:
    """One training's state between its set-up, its epochs and its final save."""

    spec: ModelSpec
    config: TrainConfig
    seed: int
    device: torch.device
    out_dir: Path
    dataset_path: str | None
    dataset_sha: str
    trajectories: np.ndarray  # the data set's (N, 7, 79), before scaling
    scaler: MinMaxScaler | None  # InfoGAN: data scaled to [-1, 1]
    data: torch.Tensor  # what the model trains on, on ``device``
    module: torch.nn.Module
    trainer: _VAETrainer | _InfoGANTrainer
    order: torch.Generator  # mini-batch order (CPU)
    noise: torch.Generator  # training noise (on ``device``)
    identity: dict[str, Any]  # what a checkpoint must match to be resumed
    start: int = 0  # epochs done
    history: list[dict] = field(default_factory=list)  # one log row per epoch done
    elapsed: float = 0.0  # training seconds of the epochs done

    @property
    def ckpt_path(self) -> Path:
        return self.out_dir / CHECKPOINT_FILE

    @property
    def log_path(self) -> Path:
        return self.out_dir / LOG_FILE

    @property
    def columns(self) -> tuple[str, ...]:
        return LOG_COLUMNS[self.spec.family]


def _set_up(spec: ModelSpec, dataset: str | os.PathLike | Dataset, out_dir: Path,
            config: TrainConfig, seed: int, dev: torch.device) -> _Run:
    """The data (InfoGAN: min-max scaled), the module from the seed's initialisation stream,
    its optimisers (the family's trainer) and the batch-order and noise generators."""
    ds, ds_path = _as_dataset(dataset)
    traj = contracts.check_trajectories(ds.trajectories)
    if traj.shape[0] < 2:
        raise ValueError(f'need at least 2 demonstrations to train, got {traj.shape[0]}')
    ds_sha = ds.metadata.get('sha256') or trajectories_sha256(traj)

    scaler = (MinMaxScaler.fit(traj, config.data_scaling) if spec.family == FAMILY_INFOGAN
              else None)
    data_np = scaler.transform(traj) if scaler is not None else traj
    data = torch.from_numpy(np.ascontiguousarray(data_np, dtype=np.float32)).to(dev)

    init_seed, order_seed, noise_seed = _seeds(seed)
    torch.manual_seed(init_seed)
    module = build_module(spec.family, spec.latent_dim).to(dev)
    trainer = _TRAINERS[spec.family](module, spec, config)
    if scaler is not None and config.generator_smoothing > 1:
        module.generator.set_smoothing(config.generator_smoothing, scaler.torch_params('cpu'))
    order = torch.Generator('cpu').manual_seed(order_seed)
    noise = torch.Generator(dev).manual_seed(noise_seed)

    identity = {'spec': spec.to_dict(), 'seed': int(seed), 'dataset_sha256': ds_sha,
                'config': config.to_dict()}
    return _Run(spec, config, seed, dev, out_dir, ds_path, ds_sha, traj, scaler, data, module,
                trainer, order, noise, identity)


def _resume(run: _Run) -> bool:
    """Load the checkpoint in ``run.out_dir`` if there is one (module, optimisers, RNG states,
    trainer state, log history); True when it already holds every epoch and the finished
    model.  A folder with a model but no checkpoint raises FileExistsError."""
    ckpt_path, config, out_dir = run.ckpt_path, run.config, run.out_dir
    if ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path)
        _check_resume(ckpt, run.identity, ckpt_path)
        if ckpt['epoch'] > config.epochs:
            raise CheckpointError(f'{ckpt_path} has {ckpt["epoch"]} epochs, more than the '
                                  f'{config.epochs} asked for; use --overwrite to restart')
        run.module.load_state_dict(ckpt['module'])
        for name, opt in run.trainer.optimizers().items():
            opt.load_state_dict(ckpt['optimizers'][name])
        run.order.set_state(ckpt['rng']['order'])
        run.noise.set_state(ckpt['rng']['noise'].to('cpu'))
        run.trainer.load_state(ckpt['trainer'])
        run.start, run.history = int(ckpt['epoch']), list(ckpt['history'])
        run.elapsed = ckpt['elapsed_s']
        if run.start == config.epochs and (out_dir / SPEC_FILE).exists():
            return True
        logger.info('%s: resuming at epoch %d of %d from %s', run.spec.model_id, run.start,
                    config.epochs, ckpt_path)
    elif out_dir.exists() and any((out_dir / n).exists() for n in (SPEC_FILE, WEIGHTS_FILE)):
        raise FileExistsError(f'{out_dir} already holds a model without a checkpoint to resume; '
                              'use another folder or overwrite=True (--overwrite)')
    return False


def _save_checkpoint(run: _Run, epoch: int) -> None:
    """A resumable checkpoint after ``epoch`` epochs (written atomically)."""
    torch_save_atomic(run.ckpt_path, {
        'format': CHECKPOINT_FORMAT, 'epoch': epoch, **run.identity,
        'module': run.module.state_dict(),
        'optimizers': {k: o.state_dict() for k, o in run.trainer.optimizers().items()},
        'rng': {'order': run.order.get_state(), 'noise': run.noise.get_state().cpu()},
        'trainer': run.trainer.state(), 'history': run.history, 'elapsed_s': run.elapsed})


def _run_epoch(run: _Run, epoch: int) -> dict:
    """Epoch ``epoch`` (0-based) of the family's step: the beta-VAE loss of eq. (7) with the
    beta schedule of Section 6.2, or the InfoGAN game of eq. (9); its row is logged."""
    t0 = time.perf_counter()
    row = run.trainer.run_epoch(run.data, _batches(run.data.shape[0], run.config.batch_size,
                                                   run.order), run.noise)
    run.trainer.after_epoch(row, epoch)
    dt = time.perf_counter() - t0
    run.elapsed += dt
    row = {'epoch': epoch + 1, **row, 'seconds': dt}
    run.history.append(row)
    _append_log(run.log_path, run.columns, row)
    return row


def _train_epochs(run: _Run, progress: bool,
                  callback: Callable[[int, dict], None] | None) -> None:
    """The epochs from ``run.start`` to ``config.epochs``, a checkpoint every
    ``checkpoint_every`` epochs and after the last one."""
    config, columns = run.config, run.columns
    bar = None
    if progress:
        bar = tqdm(total=config.epochs, initial=run.start, desc=run.spec.model_id, unit='epoch',
                   dynamic_ncols=True, file=sys.stderr)
    try:
        for epoch in range(run.start, config.epochs):
            row = _run_epoch(run, epoch)
            if bar is not None:
                bar.set_postfix({k: f'{row[k]:.4g}' for k in columns[1:-1]}, refresh=False)
                bar.update(1)
            if (epoch + 1) % config.checkpoint_every == 0 or epoch + 1 == config.epochs:
                _save_checkpoint(run, epoch + 1)
            if callback is not None:
                callback(epoch + 1, row)
    finally:
        if bar is not None:
            bar.close()


def _save_final(run: _Run) -> dict[str, Any]:
    """The finished model (registry.save_model: weights and spec with Table 1 / 2's columns);
    returns the spec dict as written."""
    spec, config, scaler = run.spec, run.config, run.scaler
    record = {
        'model_id': spec.model_id, 'family': spec.family, 'latent_dim': spec.latent_dim,
        'prior': spec.prior, 'kl_threshold': spec.kl_threshold, 'info_lambda': spec.info_lambda,
        'trajectory_shape': list(contracts.TRAJECTORY_SHAPE),
        'scaler': scaler.to_dict() if scaler is not None else None,
        'epochs': config.epochs, 'train_config': config.to_dict(), 'seed': int(run.seed),
        'device': str(run.device), 'train_seconds': run.elapsed,
        'dataset': {'path': run.dataset_path, 'sha256': run.dataset_sha,
                    'size': int(run.trajectories.shape[0])},
        'versions': {**package_versions('torch', 'numpy'), 'python': platform.python_version()},
        **run.trainer.final(run.history, run.data),
    }
    save_model(run.out_dir, run.module, record)
    logger.info('%s: trained %d epochs -> %s', spec.model_id, config.epochs, run.out_dir)
    return json.loads((run.out_dir / SPEC_FILE).read_text())


# --- CLI -----------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='train_generative_model',
        description='Train beta-VAE / InfoGAN trajectory models (paper Section 5.1, App. C) '
                    'into OUTPUT/<model_id>/; an interrupted training resumes when rerun.')
    p.add_argument('--dataset', required=True, help='demonstration data set folder')
    p.add_argument('--model', nargs='+', metavar='ID',
                   help='grid ids (VAE1..VAE9, GAN1..GAN9), or a profile name (quick, study, '
                        "paper) for the profile's whole grid; omit to give --family etc. instead")
    p.add_argument('--family', choices=grid_mod.FAMILIES)
    p.add_argument('--latent-dim', type=int, help='N_alpha (explicit spec)')
    p.add_argument('--kl-threshold', type=float, help='beta-VAE KL threshold (explicit spec)')
    p.add_argument('--lambda', dest='info_lambda', type=float,
                   help='InfoGAN lambda (explicit spec)')
    p.add_argument('--model-id', help='id / folder name for an explicit spec')
    p.add_argument('--profile', choices=tuple(grid_mod.PROFILES), default='quick',
                   help='default epochs, lr and beta schedule (default: quick)')
    p.add_argument('--epochs', type=int)
    p.add_argument('--batch-size', type=int)
    p.add_argument('--lr', type=float)
    p.add_argument('--beta-start', type=float, help='beta-VAE: first nonzero beta')
    p.add_argument('--beta-growth', type=float,
                   help='beta-VAE: factor on beta per epoch while KL > threshold')
    p.add_argument('--checkpoint-every', type=int, help='epochs between checkpoints')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--device', default='auto', help="'auto' (GPU when present), 'cpu', 'cuda'")
    p.add_argument('--threads', type=int, help='torch CPU threads (default: torch default)')
    p.add_argument('--output', required=True, help='models folder; each model in OUTPUT/<id>/')
    p.add_argument('--overwrite', action='store_true', help='discard an existing model/checkpoint')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--log-level', default='INFO')
    return p


def _specs_from_args(args: argparse.Namespace, p: argparse.ArgumentParser) -> list[ModelSpec]:
    explicit = [args.family, args.latent_dim, args.kl_threshold, args.info_lambda]
    if args.model:
        if any(v is not None for v in explicit):
            p.error('give either --model or --family/--latent-dim/--kl-threshold/--lambda')
        specs: list[ModelSpec] = []
        for name in args.model:
            specs += list(grid_mod.grid(name)) if name in grid_mod.PROFILES else [
                grid_mod.get_spec(name)]
        return specs
    if args.family is None or args.latent_dim is None:
        p.error('give --model ID, or --family and --latent-dim (+ --kl-threshold / --lambda)')
    return [grid_mod.make_spec(args.family, args.latent_dim, args.kl_threshold,
                               args.info_lambda, args.model_id)]


def main(argv: list[str] | None = None) -> int:
    """Console script ``train_generative_model``."""
    p = _parser()
    args = p.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(),
                        format='%(asctime)s %(levelname)s %(name)s: %(message)s')
    try:
        specs = _specs_from_args(args, p)
        for spec in specs:
            config = grid_mod.profile_config(args.profile, spec.family).replace(
                epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                beta_start=args.beta_start, beta_growth=args.beta_growth,
                checkpoint_every=args.checkpoint_every)
            out = train(spec, args.dataset, Path(args.output) / spec.model_id, config,
                        seed=args.seed, device=args.device, threads=args.threads,
                        progress=not args.no_progress, overwrite=args.overwrite)
            summary = {k: out.get(k) for k in ('model_id', 'beta', 'final_losses')}
            print(json.dumps(summary, sort_keys=True), flush=True)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        logging.getLogger('train_generative_model').error('%s', e)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
