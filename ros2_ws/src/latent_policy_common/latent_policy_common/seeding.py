"""Explicit seeding in one place (as Stable-Baselines3's set_random_seed)."""
from __future__ import annotations

import random

import numpy as np


def set_random_seed(seed: int, deterministic_torch: bool = True) -> np.random.Generator:
    """Seed Python, numpy and (when installed) torch; returns a numpy Generator for the caller."""
    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    try:
        import torch
    except ImportError:  # pragma: no cover
        torch = None
    if torch is not None:
        torch.manual_seed(seed)
        if deterministic_torch:
            torch.use_deterministic_algorithms(True, warn_only=True)
    return np.random.default_rng(seed)
