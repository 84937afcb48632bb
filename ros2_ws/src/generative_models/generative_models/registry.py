"""Model folders of a campaign (models/<id>/) and loading them.

A finished model folder holds::

    weights.pt          state_dict of the BetaVAE / InfoGAN module (torch.load(weights_only=True))
    spec.json           family, latent dim, prior, scaler, beta / lambda, final losses, data set
                        sha256, seed, training config, package versions, sha256 of weights.pt
    training_log.csv    one row per epoch
    checkpoint.pt       the resumable training state (training.py)

spec.json is written last: a folder without it is an unfinished training, not a model.
"""
from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
import re
from typing import Any

import torch
from torch import nn

from generative_models.grid import FAMILIES, FAMILY_INFOGAN, FAMILY_PRIOR
from generative_models.infogan import MinMaxScaler
from generative_models.model import TrajectoryModel, build_module, resolve_device
from latent_policy_common import contracts
from latent_policy_common.files import atomic_write, read_json, write_json

MODEL_FORMAT = 'generative_models.model/1'
SPEC_FILE = 'spec.json'
WEIGHTS_FILE = 'weights.pt'
LOG_FILE = 'training_log.csv'
CHECKPOINT_FILE = 'checkpoint.pt'


# Largest N_alpha a spec may declare (the paper's grid uses 1..10; larger is a corrupt spec).
MAX_LATENT_DIM = 256


class CheckpointError(ValueError):
    """A model folder or checkpoint that is missing, corrupt or does not match its spec."""


class ModelPathError(CheckpointError):
    """A requested model that lies outside the models folder, or a name no folder can have."""


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def torch_save_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """torch.save into a temp file beside ``path``, then rename (never half a file)."""
    return atomic_write(path, lambda f: torch.save(obj, f))


def save_model(model_dir: str | os.PathLike, module: nn.Module, spec: dict[str, Any]) -> Path:
    """Write weights.pt and then spec.json (with the weights' sha256) into ``model_dir``."""
    model_dir = Path(model_dir)
    state = {k: v.detach().cpu() for k, v in module.state_dict().items()}
    buf = io.BytesIO()
    torch.save(state, buf)
    data = buf.getvalue()
    atomic_write(model_dir / WEIGHTS_FILE, lambda f: f.write(data))
    spec = dict(spec, format=MODEL_FORMAT, weights_file=WEIGHTS_FILE,
                weights_sha256=hashlib.sha256(data).hexdigest())
    write_json(model_dir / SPEC_FILE, spec)
    return model_dir


def _natural_key(name: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r'(\d+)', name)]


def list_models(models_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """Summaries of the finished models under ``models_dir`` (folders with a spec.json), sorted
    VAE1..VAE9, GAN1..GAN9 first (natural order), then other ids.

    Each entry: model_id, family, latent_dim, prior, kl_threshold, info_lambda, beta, epochs,
    final_losses, path.  Unreadable specs are skipped with an 'error' entry instead.
    """
    models_dir = Path(models_dir)
    if not models_dir.is_dir():
        raise FileNotFoundError(f'models folder {models_dir} does not exist')
    out = []
    for d in sorted(p for p in models_dir.iterdir() if (p / SPEC_FILE).is_file()):
        try:
            spec = read_json(d / SPEC_FILE)
            entry = {k: spec.get(k) for k in ('model_id', 'family', 'latent_dim', 'prior',
                                              'kl_threshold', 'info_lambda', 'beta', 'epochs',
                                              'final_losses')}
        except (OSError, ValueError) as e:
            entry = {'model_id': d.name, 'error': f'unreadable {SPEC_FILE}: {e}'}
        entry['path'] = str(d)
        out.append(entry)
    rank = {'VAE': 0, 'GAN': 1}

    def key(e):
        mid = str(e.get('model_id'))
        return (rank.get(re.sub(r'\d+$', '', mid), 2), _natural_key(mid))
    return sorted(out, key=key)


def resolve_model_dir(path_or_id: str | os.PathLike,
                      models_dir: str | os.PathLike | None = None) -> Path:
    """A model folder from a path, or from an id under ``models_dir``."""
    p = Path(path_or_id)
    if (p / SPEC_FILE).is_file():
        return p
    if models_dir is not None and (Path(models_dir) / str(path_or_id) / SPEC_FILE).is_file():
        return Path(models_dir) / str(path_or_id)
    known = ''
    if models_dir is not None and Path(models_dir).is_dir():
        ids = ', '.join(str(e['model_id']) for e in list_models(models_dir))
        known = f'; models there: {ids or "none"}'
    where = f' (models folder {models_dir})' if models_dir is not None else ''
    if p.is_dir():
        raise CheckpointError(f'{p} has no {SPEC_FILE}: not a finished model (training '
                              'interrupted? resume it with train_generative_model)')
    raise CheckpointError(f'model {str(path_or_id)!r} not found{where}{known}')


def confined_model_dir(key: str, models_dir: str | os.PathLike) -> Path:
    """The resolved folder (symlinks followed, '..' folded) of model ``key``: an id under
    ``models_dir`` or a path to a folder inside it (a relative path is taken from it).

    Model ids are the names of ``models_dir``'s direct sub-folders (what list_models lists), so
    one id names one folder: a folder deeper inside (``nest/VAE1``, or a link resolving there)
    could carry an id another folder has and is refused, as is one outside ``models_dir``.
    Raises ModelPathError for an empty key, a NUL byte, a name the file system cannot hold, or a
    folder that is not a direct sub-folder of ``models_dir``; CheckpointError when no finished
    model is there.
    """
    if not isinstance(key, str) or not key or '\x00' in key:
        raise ModelPathError(f'model {key!r}: not a model id or folder')
    if any(len(part.encode()) > 255 for part in Path(key).parts):  # NAME_MAX
        raise ModelPathError(f'model {key[:80]!r}...: a name over 255 bytes')
    base = Path(os.path.realpath(models_dir))
    try:
        folder = Path(os.path.realpath(base / key))
        if base not in folder.parents:
            raise ModelPathError(f'model {key!r} resolves to {folder}, outside the models folder '
                                 f'{base}: only models inside it are served')
        if folder.parent != base:
            raise ModelPathError(f'model {key!r} resolves to {folder}, not a direct sub-folder '
                                 f'of the models folder {base}: model ids are the names of its '
                                 'sub-folders (one folder per id), so a nested folder, which '
                                 "could carry another folder's id, is not served")
        if not (folder / SPEC_FILE).is_file():
            resolve_model_dir(folder, base)  # raises the not-found / unfinished reason
    except OSError as e:
        raise ModelPathError(f'model {key[:80]!r}...: {e.strerror or e}') from None
    return folder


def model_fingerprint(folder: str | os.PathLike) -> tuple[dict[str, Any], str]:
    """(validated spec, sha256 of the weights file) of a model folder whose spec's model_id is
    the folder's name; what a cache of loaded models is keyed by, never by what a spec claims.
    """
    folder = Path(folder)
    spec = read_spec(folder)
    if spec['model_id'] != folder.name:
        raise CheckpointError(f'{folder / SPEC_FILE} says model_id {spec["model_id"]!r} but its '
                              f'folder is {folder.name!r}: refused (a model is served under its '
                              "folder's name only)")
    weights = folder / spec.get('weights_file', WEIGHTS_FILE)
    if not weights.is_file():
        raise CheckpointError(f'weights file {weights} is missing')
    if Path(os.path.realpath(weights)).parent != Path(os.path.realpath(folder)):
        raise CheckpointError(f'weights file {weights} links outside its model folder: refused')
    return spec, file_sha256(weights)


def read_spec(model_dir: str | os.PathLike) -> dict[str, Any]:
    """The validated spec.json of a model folder."""
    path = Path(model_dir) / SPEC_FILE
    try:
        spec = read_json(path)
    except FileNotFoundError:
        raise CheckpointError(f'{path} is missing') from None
    except ValueError as e:
        raise CheckpointError(f'{path} is corrupt (not JSON): {e}') from None
    if not isinstance(spec, dict) or spec.get('format') != MODEL_FORMAT:
        fmt = spec.get('format') if isinstance(spec, dict) else None
        raise CheckpointError(f'{path}: not a {MODEL_FORMAT} spec (format {fmt!r})')
    for key in ('model_id', 'family', 'latent_dim', 'prior', 'weights_sha256'):
        if key not in spec:
            raise CheckpointError(f'{path}: missing field {key!r}')
    if not isinstance(spec['model_id'], str) or not spec['model_id']:
        raise CheckpointError(f'{path}: model_id must be a non-empty string, got '
                              f'{spec["model_id"]!r}')
    dim = spec['latent_dim']
    if isinstance(dim, bool) or not isinstance(dim, int) or not 1 <= dim <= MAX_LATENT_DIM:
        raise CheckpointError(f'{path}: latent_dim must be an integer in [1, {MAX_LATENT_DIM}], '
                              f'got {dim!r}')
    weights = spec.get('weights_file', WEIGHTS_FILE)
    if not isinstance(weights, str) or weights in ('', '.', '..') or Path(weights).name != weights:
        raise CheckpointError(f'{path}: weights_file must be a file name inside the model '
                              f'folder, got {weights!r}')
    if not isinstance(spec['weights_sha256'], str) or not re.fullmatch(
            r'[0-9a-f]{64}', spec['weights_sha256']):
        raise CheckpointError(f'{path}: weights_sha256 is not a sha256 hex digest')
    if spec['family'] not in FAMILIES:
        raise CheckpointError(f'{path}: unknown family {spec["family"]!r}')
    if spec['prior'] != FAMILY_PRIOR[spec['family']]:
        raise CheckpointError(f'{path}: prior {spec["prior"]!r} does not match family '
                              f'{spec["family"]!r}')
    if list(spec.get('trajectory_shape', contracts.TRAJECTORY_SHAPE)) != list(
            contracts.TRAJECTORY_SHAPE):
        raise CheckpointError(f'{path}: trajectory_shape {spec["trajectory_shape"]} is not '
                              f'{list(contracts.TRAJECTORY_SHAPE)}')
    if spec['family'] == FAMILY_INFOGAN and not isinstance(spec.get('scaler'), dict):
        raise CheckpointError(f'{path}: an InfoGAN spec needs its data scaler')
    return spec


def load_weights(path: str | os.PathLike, expected_sha256: str | None = None,
                 device: str | torch.device = 'cpu') -> dict[str, torch.Tensor]:
    """A state_dict from ``path`` (weights_only=True), checked against ``expected_sha256``."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f'weights file {path} is missing')
    if expected_sha256 is not None and file_sha256(path) != expected_sha256:
        raise CheckpointError(f'{path} is corrupt: its sha256 does not match the spec')
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # torch raises several types for truncated / foreign files
        raise CheckpointError(f'{path} is corrupt or not a torch state_dict: {e}') from e
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f'{path} does not hold a state_dict of tensors')
    return state


def load_model(path_or_id: str | os.PathLike, models_dir: str | os.PathLike | None = None,
               device: str | torch.device = 'cpu') -> TrajectoryModel:
    """Load a finished model (a folder, or an id under ``models_dir``) for sampling.

    Raises CheckpointError (a ValueError) when the folder, spec or weights are missing,
    corrupt, or do not fit the spec (e.g. another latent size).
    """
    model_dir = resolve_model_dir(path_or_id, models_dir)
    spec = read_spec(model_dir)
    dev = resolve_device(device)
    state = load_weights(model_dir / spec.get('weights_file', WEIGHTS_FILE),
                         spec['weights_sha256'], dev)
    module = build_module(spec['family'], int(spec['latent_dim']))
    train_config = spec.get('train_config') or {}
    smoothing = (train_config.get('generator_smoothing', 0)
                 or train_config.get('sample_smoothing', 0))
    if smoothing and spec['family'] == FAMILY_INFOGAN and isinstance(spec.get('scaler'), dict):
        # part of the InfoGAN generator (TrainConfig.generator_smoothing: also in training;
        # TrainConfig.sample_smoothing: after training only), on raw trajectories
        module.generator.set_smoothing(
            int(smoothing), MinMaxScaler.from_dict(spec['scaler']).torch_params('cpu'))
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f'{model_dir}: weights do not match the spec ({spec["family"]}, '
                              f'latent_dim={spec["latent_dim"]}): {e}') from e
    return TrajectoryModel(module, spec, dev)
