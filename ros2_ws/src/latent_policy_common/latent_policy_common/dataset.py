"""The demonstration data set on disk (build_demonstrations writes it, every other stage reads it).

Layout of a data set folder::

    trajectories.npy   (N, 7, 79) float32 joint velocities (contracts.TRAJECTORY_SHAPE)
    goals.npy          (N, 3) float64 task states (x, y, yaw) each demonstration was planned for
    end_states.npy     (N, 6) float64 executed end states (contracts.END_STATE_FIELDS)
    active_steps.npy   (N,) int32 number of non-padded steps
    metadata.json      seed, size, versions, sha256 of trajectories.npy, planner settings

Files are written into a temp folder and renamed into place, so a data set is either complete or
absent.  An existing data set is never overwritten unless ``overwrite=True``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import os
from pathlib import Path
import shutil
import tempfile
from typing import Any, Literal

import numpy as np

from latent_policy_common import contracts
from latent_policy_common.files import read_json, write_json

ARRAYS = ('trajectories', 'goals', 'end_states', 'active_steps')


@dataclass
class Dataset:
    trajectories: np.ndarray  # (N, 7, 79) float32
    goals: np.ndarray         # (N, 3) float64
    end_states: np.ndarray    # (N, 6) float64
    active_steps: np.ndarray  # (N,) int32
    metadata: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.trajectories.shape[0])

    @property
    def sha256(self) -> str:
        return trajectories_sha256(self.trajectories)


def trajectories_sha256(trajectories: np.ndarray) -> str:
    arr = np.ascontiguousarray(trajectories, dtype=contracts.TRAJECTORY_DTYPE)
    return hashlib.sha256(arr.tobytes()).hexdigest()


def save_dataset(path: str | os.PathLike, ds: Dataset, overwrite: bool = False) -> Path:
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f'data set {path} already exists; pass overwrite=True '
                              '(CLI: --overwrite) to replace it')
    n = len(ds)
    contracts.check_trajectories(ds.trajectories)
    for name, shape in (('goals', (n, 3)), ('end_states', (n, contracts.END_STATE_DIM)),
                        ('active_steps', (n,))):
        if getattr(ds, name).shape != shape:
            raise ValueError(f'{name} must have shape {shape}, got {getattr(ds, name).shape}')
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{path.name}.', dir=path.parent))
    try:
        np.save(tmp / 'trajectories.npy', ds.trajectories.astype(np.float32))
        np.save(tmp / 'goals.npy', ds.goals.astype(np.float64))
        np.save(tmp / 'end_states.npy', ds.end_states.astype(np.float64))
        np.save(tmp / 'active_steps.npy', ds.active_steps.astype(np.int32))
        meta = dict(ds.metadata)
        meta.update(size=n, sha256=ds.sha256, trajectory_shape=list(contracts.TRAJECTORY_SHAPE),
                    dt=contracts.DT, joint_names=list(contracts.JOINT_NAMES))
        write_json(tmp / 'metadata.json', meta)
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def load_dataset(path: str | os.PathLike, verify: bool = True, mmap: bool = False) -> Dataset:
    """Load a data set folder; ``verify`` checks the trajectories' sha256 against the metadata."""
    path = Path(path)
    if not (path / 'metadata.json').is_file():
        raise FileNotFoundError(f'{path} is not a demonstration data set (no metadata.json); '
                                'build one with: build_demonstrations --output DIR')
    meta = read_json(path / 'metadata.json')
    mode: Literal['r'] | None = 'r' if mmap else None
    arrays = {name: np.load(path / f'{name}.npy', mmap_mode=mode) for name in ARRAYS}
    ds = Dataset(metadata=meta, **arrays)
    contracts.check_trajectories(ds.trajectories[:1])
    if verify and meta.get('sha256') != ds.sha256:
        raise ValueError(f'data set {path}: trajectories.npy does not match the sha256 in '
                         'metadata.json (corrupt or edited)')
    return ds
