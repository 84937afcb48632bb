"""One seeding scheme for every random stream of the graph: ``rng_for(seed, stream, *key)``.

A stream is a name in :data:`STREAMS`; its generator is derived from
``np.random.SeedSequence([seed, *STREAMS[stream], *key])``, so each (stream, key) is statistically
independent of every other and never depends on which draws came before (e.g. the permutations
of test (l, d, r) do not change when another test is skipped).  Keys are non-negative integers
(an iteration, a batch, an anchor index).

The table keeps the entropy words each use had before it existed, so every result (the committed
study figures, the bit-identical curves the tests assert) is unchanged.  The ids are unique within
one family (one kind of seed); two families never draw from the same seed's meaning:

- ``em_*``: EM training (``EMConfig.seed``), keyed by iteration (scenes, action noise, minibatch
  order) or by an evaluation index (held-out scenes).
- ``dip_*``, ``mmd_*``, ``l3_*``, ``pr_*``: one model's evaluation (``EvaluationSettings.seed``;
  ``pr_reference`` uses ``pr_reference_seed``).
- ``demo_human``: the data set's seed (``build_dataset(seed=...)``), keyed by demonstration
  index and attempt (yumi_sim_bridge.human_planner); the v1 planner draws its goals from
  ``default_rng(seed)`` itself (kept as it was: committed data sets come from it).
- ``gm_training``: a generative model's training seed, whose first three state words seed
  torch's weight initialisation, the batch order and the sampling noise (in that order).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch is imported only by the one helper that needs it
    import torch

STREAMS: dict[str, tuple[int, ...]] = {
    # EM training: SeedSequence([seed, id, iteration]) (em_trainer.em)
    'em_scenes': (0,),
    'em_actions': (1,),
    'em_minibatch': (2,),
    'em_evaluation': (3,),
    # One model's evaluation: SeedSequence([seed, id, *key]) (evaluator.pipeline and measures)
    'dip_latents': (1,),
    'dip_training': (2,),
    'mmd_permutations': (3,),
    'l3_anchors': (4,),
    'l3_ball': (5,),
    'l3_split': (6,),
    'pr_latents': (7,),
    'pr_reference': (8,),
    # Demonstrations of the 'human' planner: SeedSequence([seed, id, index, attempt])
    'demo_human': (23,),
    # Generative model training: SeedSequence(seed) (generative_models.training)
    'gm_training': (),
}
"""Stream name -> the entropy words between the seed and the key."""


def seed_sequence(seed: int, stream: str, *key: int) -> np.random.SeedSequence:
    """The SeedSequence of one named stream and key, derived from ``seed``."""
    if stream not in STREAMS:
        raise ValueError(f'unknown random stream {stream!r}; expected one of {sorted(STREAMS)}')
    if any(int(k) < 0 for k in key):
        raise ValueError(f'random stream keys must be >= 0; got {key}')
    return np.random.SeedSequence([int(seed), *STREAMS[stream], *(int(k) for k in key)])


def rng_for(seed: int, stream: str, *key: int) -> np.random.Generator:
    """A numpy Generator for one named stream and key (see :func:`seed_sequence`)."""
    return np.random.default_rng(seed_sequence(seed, stream, *key))


def seed_words(seed: int, stream: str, *key: int, n: int = 1,
               dtype: type = np.uint32) -> np.ndarray:
    """``n`` seed words of one stream (e.g. scene seeds, or integer seeds for torch)."""
    return seed_sequence(seed, stream, *key).generate_state(n, dtype)


def torch_generator(seed: int, stream: str, *key: int, device: str = 'cpu') -> torch.Generator:
    """A torch Generator seeded with the first uint32 word of one stream."""
    # deferred: torch is not a dependency of latent_policy_common (package.xml); the
    # simulator and evaluator nodes import this module and never load torch (~3.3 s of
    # import, python -c after their node modules, median of 5 runs under load)
    import torch
    return torch.Generator(device).manual_seed(int(seed_words(seed, stream, *key)[0]))


__all__ = ['STREAMS', 'rng_for', 'seed_sequence', 'seed_words', 'torch_generator']
