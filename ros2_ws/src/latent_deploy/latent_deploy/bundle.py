"""Policy bundles: one self-contained folder that deploys a trained visuomotor policy (ROS-free).

    export_policy --policy runs/quick/policies/VAE5/0 --output runs/deploy/VAE5_0.bundle

A bundle folder holds

* ``policy.pt``   -- ``{'pi': state_dict}`` of pi_theta(alpha | s) (policies.ImagePolicy)
                     from one checkpoint of an EM run (torch.load(weights_only=True));
* ``models/<model_id>/`` -- the generative model g(alpha) as a registry of one model folder
                     (``weights.pt`` + ``spec.json``), which trajectory_generator serves as it
                     is (models_dir = ``models/``; a model is served under its folder's name);
* ``bundle.json`` -- the spec: model id, family, latent size N_alpha, prior and the resolved
                     squash u -> alpha, the policy input (image_size, observation size), the
                     run's EMConfig, the source run and iteration, package versions, and the
                     sha256 of every file (checked on load).

:func:`load_bundle` rebuilds pi_theta exactly as the trainer built it (same EMConfig fields) and
:meth:`PolicyBundle.act` is EMTrainer.act for one image: the same area downscale, the same mean
or Gaussian sample, the same squash.  So in kinematic mode a deployed pick gets the trainer's
evaluation reward bit for bit (tests/latent_deploy).

torch, em_trainer, generative_models and the simulator are imported by the functions that
export a bundle or act with it ('deferred: spec readers' at each): the deploy launch file
(latent_policy_bringup/launch/deploy.launch.py) imports this module to read a bundle's spec,
and those imports would add ~4.4 s to that (torch ~3.5 s, the simulator's pybullet ~0.9 s:
python -c after importing this module, median of 5 runs on the project's 2-core machine under
load).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
from pathlib import Path
import platform
import shutil
import sys
import tempfile
from typing import Any, Optional

import numpy as np

from latent_policy_common.files import package_versions, write_json

BUNDLE_FORMAT = 'latent_policy_bundle/2'
SPEC_FILE = 'bundle.json'
POLICY_FILE = 'policy.pt'
# The generator is a registry of one model: models/<model_id>/ (the generator node serves a
# model only under its folder's name, so a bundle cannot pass one model off as another).
MODELS_DIR = 'models'
# Policy input: the trainer's scenes are rendered by YumiSim at its default size (the CLI and
# the campaign's yumi_sim both use it); images of another aspect ratio would distort the scene.
ASPECT_TOLERANCE = 0.02


class BundleError(ValueError):
    """A bundle (or the run it is made from) is missing, inconsistent or corrupt."""


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for chunk in iter(lambda: f.read(1 << 20), b''):
            h.update(chunk)
    return h.hexdigest()


def default_model(run_dir: Path) -> tuple[str, Optional[Path]]:
    """(model id, models dir) of a campaign run folder ``<campaign>/policies/<model>/<seed>``."""
    run_dir = Path(run_dir).resolve()
    models = run_dir.parents[2] / 'models' if len(run_dir.parents) > 2 else None
    return run_dir.parent.name, (models if models is not None and models.is_dir() else None)


def _checkpoint(run_dir: Path, iteration: Optional[int]) -> tuple[int, Path]:
    from em_trainer.runs import RunFolder  # deferred: spec readers (module docstring)
    found = RunFolder(run_dir).checkpoints()
    if not found:
        raise BundleError(f'{run_dir} holds no checkpoints (checkpoints/iter_*.pt): not an EM '
                          'run folder, or no iteration finished yet')
    if iteration is None or iteration < 0:
        return found[-1]
    for it, path in found:
        if it == iteration:
            return it, path
    raise BundleError(f'{run_dir} has no checkpoint after iteration {iteration}; kept: '
                      f'{", ".join(str(i) for i, _ in found)}')


def export_bundle(run_dir: str | os.PathLike, output: str | os.PathLike,
                  models_dir: str | os.PathLike | None = None, model: str | None = None,
                  iteration: Optional[int] = None) -> Path:
    """Write the bundle of one EM run's checkpoint (latest by default) to ``output``.

    ``model`` / ``models_dir`` default to the campaign layout (policies/<model>/<seed>,
    models/ beside policies/).  ``output`` must not exist (nothing is overwritten); the folder
    appears complete or not at all (written beside it, then renamed).
    """
    # deferred: spec readers (module docstring)
    import torch

    from em_trainer.actions import resolve_squash
    from em_trainer.em import METHOD_LATENT, EMConfig
    from generative_models.registry import SPEC_FILE as MODEL_SPEC
    from generative_models.registry import read_spec, resolve_model_dir
    from yumi_sim_bridge.simulator import DEFAULT_HEIGHT, DEFAULT_WIDTH

    run_dir, output = Path(run_dir), Path(output)
    if output.exists():
        raise BundleError(f'{output} exists; choose another output (bundles are never '
                          'overwritten)')
    guess_model, guess_models = default_model(run_dir)
    iteration, ckpt = _checkpoint(run_dir, iteration)
    state = torch.load(ckpt, map_location='cpu', weights_only=True)
    cfg = EMConfig.from_dict(state['config'])
    if cfg.method != METHOD_LATENT:
        raise BundleError(f'{run_dir} is a {cfg.method!r} run: only latent-action policies '
                          'deploy (the baseline has no generative model)')
    model_dir = resolve_model_dir(model or guess_model, models_dir or guess_models)
    gspec = read_spec(model_dir)
    if int(gspec['latent_dim']) != cfg.latent_dim or gspec['prior'] != cfg.prior:
        raise BundleError(f'{model_dir} ({gspec["model_id"]}: N_alpha {gspec["latent_dim"]}, '
                          f'prior {gspec["prior"]}) is not the model of {run_dir} (N_alpha '
                          f'{cfg.latent_dim}, prior {cfg.prior})')
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{output.name}.', dir=output.parent))
    try:
        torch.save({'pi': state['pi']}, tmp / POLICY_FILE)
        gdir = tmp / MODELS_DIR / gspec['model_id']
        gdir.mkdir(parents=True)
        for name in (gspec.get('weights_file', 'weights.pt'), MODEL_SPEC):
            shutil.copy2(model_dir / name, gdir / name)
        files = sorted(p for p in tmp.rglob('*') if p.is_file())
        spec = {
            'format': BUNDLE_FORMAT,
            'model_id': gspec['model_id'], 'family': gspec['family'],
            'latent_dim': cfg.latent_dim, 'prior': cfg.prior,
            'action_squash': resolve_squash(cfg.prior, cfg.action_squash),
            'image_size': cfg.image_size,
            'observation_width': DEFAULT_WIDTH, 'observation_height': DEFAULT_HEIGHT,
            'em_config': cfg.to_dict(),
            'source': {'run_dir': str(run_dir.resolve()), 'iteration': iteration,
                       'checkpoint': ckpt.name, 'checkpoint_sha256': file_sha256(ckpt),
                       'model_dir': str(model_dir.resolve())},
            'versions': {**package_versions('torch', 'numpy'),
                         'python': platform.python_version()},
            'files': {str(p.relative_to(tmp)): file_sha256(p) for p in files},
        }
        write_json(tmp / SPEC_FILE, spec)
        os.replace(tmp, output)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return output


def read_bundle_spec(path: str | os.PathLike, verify: bool = True) -> dict[str, Any]:
    """bundle.json of a bundle folder, with every listed file's sha256 checked."""
    path = Path(path)
    try:
        spec = json.loads((path / SPEC_FILE).read_text())
    except FileNotFoundError:
        raise BundleError(f'{path} is not a policy bundle (no {SPEC_FILE}); make one with '
                          'export_policy') from None
    except ValueError as e:
        raise BundleError(f'{path / SPEC_FILE} is corrupt: {e}') from None
    if not isinstance(spec, dict) or spec.get('format') != BUNDLE_FORMAT:
        raise BundleError(f'{path / SPEC_FILE}: not a {BUNDLE_FORMAT} spec')
    if verify:
        for rel, digest in spec['files'].items():
            f = path / rel
            if not f.is_file():
                raise BundleError(f'{path}: {rel} is missing')
            if file_sha256(f) != digest:
                raise BundleError(f'{path}: {rel} does not match its sha256 in {SPEC_FILE}')
    return spec


class PolicyBundle:
    """pi_theta of a bundle, acting on one image at a time (module docstring)."""

    def __init__(self, path: str | os.PathLike, device: str = 'cpu'):
        # deferred: spec readers (module docstring)
        import torch

        from em_trainer.em import EMConfig, make_action_space
        from em_trainer.policies import ImagePolicy
        self.path = Path(path)
        self.spec = read_bundle_spec(self.path)
        self.config = EMConfig.from_dict(self.spec['em_config'])
        cfg = self.config
        self.action_space = make_action_space(cfg)
        self.pi = ImagePolicy(self.action_space.dim, cfg.cnn_channels, cfg.cnn_hidden_sizes,
                              init_log_std=float(np.log(cfg.resolved_init_std)),
                              min_log_std=float(np.log(cfg.min_std)),
                              max_log_std=float(np.log(cfg.max_std)))
        state = torch.load(self.path / POLICY_FILE, map_location=device, weights_only=True)
        self.pi.load_state_dict(state['pi'])
        self.pi.eval()
        self._generator = None
        self.device = device

    @property
    def model_id(self) -> str:
        return self.spec['model_id']

    @property
    def latent_dim(self) -> int:
        return int(self.spec['latent_dim'])

    @property
    def models_dir(self) -> Path:
        """The bundle's model registry (the generator node's ``models_dir``)."""
        return self.path / MODELS_DIR

    @property
    def generator_dir(self) -> Path:
        return self.models_dir / self.model_id

    def generator(self):
        """The bundle's generative model (loaded on first use)."""
        if self._generator is None:
            from generative_models.registry import load_model  # deferred: spec readers
            self._generator = load_model(self.generator_dir, device=self.device)
        return self._generator

    def check_image(self, image: np.ndarray) -> np.ndarray:
        """An (H, W, 3) uint8 observation the policy can take, or ValueError with the reason."""
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f'image must be (H, W, 3) uint8; got {img.shape} {img.dtype}')
        h, w = img.shape[:2]
        size = self.config.image_size
        if size and min(h, w) < size:
            raise ValueError(f'image {w}x{h} is smaller than the policy input {size}x{size}')
        want = self.spec['observation_width'] / self.spec['observation_height']
        if abs((w / h) / want - 1.0) > ASPECT_TOLERANCE:
            raise ValueError(f'image {w}x{h} has aspect {w / h:.3f}; the policy was trained on '
                             f'{self.spec["observation_width"]}x'
                             f'{self.spec["observation_height"]} images (aspect {want:.3f})')
        return img

    def act(self, image: np.ndarray, sample: bool = False,
            rng: Optional[np.random.Generator] = None) -> np.ndarray:
        """alpha (N_alpha,) float32 for one image: pi_theta's mean, or a sample with ``rng``
        (EMTrainer.act, em_trainer/em.py)."""
        # deferred: spec readers (module docstring)
        import torch

        from em_trainer.em import downscale_images
        img = self.check_image(image)
        with torch.no_grad():
            mean, log_std = self.pi(downscale_images(img[None], self.config.image_size))
        u = mean.numpy()
        if sample:
            if rng is None:
                raise ValueError('a sampled action needs an explicit rng')
            u = u + np.exp(log_std.numpy()) * rng.standard_normal(u.shape).astype(np.float32)
        return self.action_space.to_latents(u)[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description='export_policy: write a self-contained policy '
                                 'bundle (policy + generator state_dicts, JSON spec, sha256) '
                                 'from an EM run folder')
    ap.add_argument('--policy', required=True, help='EM run folder (policies/<model>/<seed>)')
    ap.add_argument('--output', required=True, help='bundle folder to create')
    ap.add_argument('--iteration', type=int, default=-1,
                    help='checkpoint after this many iterations (default: the latest)')
    ap.add_argument('--model', help="model id or folder (default: the run folder's parent name)")
    ap.add_argument('--models-dir', help='registry folder (default: models/ of the campaign)')
    args = ap.parse_args(argv)
    from generative_models.registry import CheckpointError  # deferred: spec readers
    try:
        out = export_bundle(args.policy, args.output, args.models_dir, args.model,
                            args.iteration)
    except (BundleError, CheckpointError, FileNotFoundError) as e:
        print(f'export_policy: {e}', file=sys.stderr)
        return 2
    spec = read_bundle_spec(out)
    print(f'export_policy: {out} ({spec["model_id"]}, N_alpha {spec["latent_dim"]}, iteration '
          f'{spec["source"]["iteration"]} of {spec["source"]["run_dir"]})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
