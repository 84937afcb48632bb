"""EM policy search over latent actions (paper Section 4, Algorithm 1, eqs. (4)-(6)).

One iteration (:meth:`EMTrainer.run_iteration`) is one pass of Algorithm 1's outer loop; the
steps are numbered as the lines of Algorithm 1 and marked so in the code:

1. sample states s_i ~ p(s): N scene seeds (derived from the run seed and the iteration, so a
   resumed run draws the same scenes), reset the environment: images s_i and task states z_i;
2. sample actions u_i ~ pi_theta(. | s_i) -- always from pi_theta, never from q_phi (Section
   4.1) --, alpha_i = squash(u_i);
3. generate motor actions tau_i = g(alpha_i);
4. execute them and obtain the terminal rewards r_i;
then ``inner_rounds`` times (Algorithm 1's inner "repeat"):
5. E-step (eq. 5, the TRPO form of the E-step objective eq. 4): maximise
   E[q_phi(u|z)/pi_theta(u|s) A - kl_coef KL(q_phi(.|z) || pi_theta(.|s))] over phi,
   A = r - V(z), up to ``e_epochs`` minibatch epochs inside a KL trust region of radius
   ``e_kl_limit`` (TRPO's constraint); pi_theta is the (frozen) policy that drew the samples,
   so the ratio is a proper importance weight;
6. M-step (eq. 6): minimise KL(q_phi(.|z) || pi_theta(.|s)) over theta, supervised on the
   images (input remapping, Appendix A);
and once:
7. update the value function V(z) on the batch's rewards.

Randomness: network initialisation uses ``config.seed``; every iteration's scene seeds, action
noise and minibatch orders come from ``latent_policy_common.seeding`` (streams em_scenes,
em_actions, em_minibatch keyed by the iteration; em_evaluation for held-out scenes), so a run
is a pure function of (seed, environment) on CPU, and a run resumed from the checkpoint of
iteration k continues exactly as the uninterrupted run (no RNG state to save).
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
import logging
import time
from typing import Any, Callable, NamedTuple, Optional

import numpy as np
import torch
import torch.nn.functional as F

from em_trainer.actions import (
    SQUASH_AUTO,
    SQUASHES,
    LatentActionSpace,
    TrajectoryActionSpace,
    basis_of_kind,
    displacement_matched_std,
    resolve_squash,
)
from em_trainer.environment import Environment, check_execute_output, check_reset_output
from em_trainer.policies import (
    ImagePolicy,
    ValueFunction,
    VariationalPolicy,
    diag_gaussian_kl,
    diag_gaussian_log_prob,
)
from latent_policy_common import contracts
from latent_policy_common.graph_contract import (
    EM_CONFIG_DEFAULT,
    EM_CONFIG_FAST,
    EM_CONFIG_PAPER,
    EM_CONFIG_TUNED,
)
from latent_policy_common.seeding import rng_for, seed_words, torch_generator

logger = logging.getLogger('em_trainer')

METHOD_LATENT = 'latent'
METHOD_TRAJECTORY_SPACE = 'trajectory_space'
METHODS = (METHOD_LATENT, METHOD_TRAJECTORY_SPACE)
KL_REFERENCE_SAMPLING = 'sampling'
KL_REFERENCE_CURRENT = 'current'

# Initial std of both policies' Gaussians when EMConfig.init_std is None (docs/em_tuning.md).
INIT_STD_LATENT = 0.7
INIT_STD_TRAJECTORY = 0.5  # rad/s per element of the 553-dim trajectory (the baseline)
_LOG_RATIO_MAX = 20.0  # overflow guard on log(q/pi); far outside any trust region
# (image, z) pairs of the tuned M-step buffer (docs/em_tuning.md); a larger batch fills it.
TUNED_M_BUFFER_SIZE = 512


@dataclass
class EMConfig:
    """Hyper-parameters of one EM training run (JSON-serialisable; stored in config.json)."""

    method: str = METHOD_LATENT
    """'latent' (the paper: policy over the generative model's latent) or 'trajectory_space'
    (the baseline: the same optimiser over the 553-dim trajectory, no generative model)."""
    trajectory_basis: int = 0
    """The baseline's action ('trajectory_space' only): 0, the 553 velocities themselves (kind
    'white', v1); K >= 2, K radial-basis weights per joint (kind 'rbf<K>',
    em_trainer.actions.rbf_basis: smooth correlated noise in trajectory space)."""
    seed: int = 0
    """Run seed: network initialisation, scene seeds, action noise, minibatch orders."""
    iterations: int = 50
    """Total EM iterations of the run (may be raised when resuming)."""
    batch_size: int = 64
    """N of Algorithm 1: episodes (scenes) per iteration."""
    latent_dim: int = 3
    """Na, the generative model's latent size (ignored for 'trajectory_space')."""
    prior: str = contracts.PRIOR_NORMAL
    """The generative model's latent prior: 'normal' (beta-VAE) or 'uniform' (InfoGAN)."""
    action_squash: str = SQUASH_AUTO
    """u -> alpha: 'auto' (identity for 'normal', tanh for 'uniform'), 'none', 'tanh', 'clip'."""
    init_std: Optional[float] = None
    """Initial std of both policies' Gaussians; None: INIT_STD_LATENT (0.7) for 'latent',
    INIT_STD_TRAJECTORY (0.5 rad/s per element) for 'trajectory_space' (docs/em_tuning.md)."""
    min_std: float = 0.01
    """Lower clamp of the policies' std (keeps exploration and log-probs finite)."""
    max_std: float = 2.0
    """Upper clamp of the policies' std."""
    kl_coef: float = 0.5
    """Weight of the KL(q_phi || pi_theta) term in eq. (5) (docs/em_tuning.md)."""
    kl_reference: str = KL_REFERENCE_SAMPLING
    """pi_theta in eq. (5)'s KL term: 'sampling' (the policy that drew the batch) or 'current'
    (re-evaluated after each M-step of the inner loop; differs only when inner_rounds > 1)."""
    normalize_advantages: bool = True
    """Standardise A = r - V(z) over the batch (zero mean, unit std) before eq. (5); scales the
    surrogate against the KL term independently of the reward's scale."""
    inner_rounds: int = 1
    """Repetitions of (E-step, M-step) per iteration (Algorithm 1's inner 'repeat')."""
    e_epochs: int = 20
    """Minibatch epochs of the E-step per round (at most: see e_kl_limit)."""
    e_kl_limit: Optional[float] = 1.0
    """Trust-region radius delta (nats) of the E-step, as TRPO's constraint: an epoch whose
    result has batch-mean KL(q_phi || pi_theta) > delta is undone (parameters and Adam state)
    and the E-step ends.  None: fixed epochs only, the plain penalty form of eq. (5)
    (docs/em_tuning.md)."""
    e_minibatch: int = 32
    """E-step minibatch size."""
    e_lr: float = 3e-3
    """Adam learning rate of q_phi."""
    m_epochs: int = 12
    """Minibatch epochs of the M-step per round, over the M-step buffer (docs/em_tuning.md)."""
    m_minibatch: int = 64
    """M-step minibatch size."""
    m_lr: float = 3e-3
    """Adam learning rate of pi_theta."""
    m_holdout: float = 0.0
    """Early stopping of the M-step (issue 24; 0: off, the tuned path): this fraction of the
    M-step buffer, drawn anew each round, is held out of the minibatches, and the round stops
    once the held-out eq. (6) loss has not improved for ``m_patience`` epochs (at most
    m_epochs), keeping the weights of its best epoch."""
    m_patience: int = 1
    """Epochs without a held-out improvement before an early-stopped M-step round ends."""
    m_buffer_size: int = TUNED_M_BUFFER_SIZE
    """(image, z) pairs of the most recent iterations used by the M-step (eq. (6) needs no
    actions or rewards); batch_size gives the paper's current-batch-only M-step
    (docs/em_tuning.md)."""
    value_epochs: int = 20
    """Minibatch epochs of the value regression V(z) -> r per iteration."""
    value_minibatch: int = 32
    """Value-function minibatch size."""
    value_lr: float = 3e-3
    """Adam learning rate of V."""
    hidden_sizes: tuple = (64, 64)
    """Hidden layers of q_phi and V (tanh MLPs on normalised z)."""
    cnn_channels: tuple = (8, 16, 16)
    """Channels of pi_theta's three conv layers."""
    cnn_hidden_sizes: tuple = (64,)
    """Hidden layers of pi_theta's MLP after the conv features."""
    image_size: int = 64
    """Images are area-downscaled to image_size x image_size before pi_theta (0: as given)."""
    reward_target: float = 0.5
    """Mean batch reward whose first crossing defines 'episodes to target'."""
    keep_checkpoints: int = 3
    """Checkpoints kept in the run folder (the newest; 0 keeps all)."""

    def __post_init__(self) -> None:
        self.hidden_sizes = tuple(int(h) for h in self.hidden_sizes)
        self.cnn_channels = tuple(int(c) for c in self.cnn_channels)
        self.cnn_hidden_sizes = tuple(int(h) for h in self.cnn_hidden_sizes)
        if self.method not in METHODS:
            raise ValueError(f'unknown method {self.method!r}; expected one of {METHODS}')
        if self.prior not in contracts.PRIORS:
            raise ValueError(f'unknown prior {self.prior!r}; expected one of {contracts.PRIORS}')
        if self.action_squash not in SQUASHES:
            raise ValueError(f'unknown action_squash {self.action_squash!r}')
        if self.kl_reference not in (KL_REFERENCE_SAMPLING, KL_REFERENCE_CURRENT):
            raise ValueError(f'unknown kl_reference {self.kl_reference!r}')
        for name in ('iterations', 'batch_size', 'inner_rounds', 'e_epochs', 'e_minibatch',
                     'm_epochs', 'm_minibatch', 'm_buffer_size', 'value_epochs',
                     'value_minibatch'):
            if getattr(self, name) < 1:
                raise ValueError(f'{name} must be >= 1; got {getattr(self, name)}')
        if self.trajectory_basis:
            if self.method != METHOD_TRAJECTORY_SPACE:
                raise ValueError('trajectory_basis needs method trajectory_space')
            basis_of_kind(f'rbf{self.trajectory_basis}')  # 2 <= K <= 79
        if self.method == METHOD_LATENT and self.latent_dim < 1:
            raise ValueError(f'latent_dim must be >= 1; got {self.latent_dim}')
        if not 0.0 < self.min_std <= self.max_std:
            raise ValueError(f'need 0 < min_std <= max_std; got {self.min_std}, {self.max_std}')
        if self.init_std is not None and not self.min_std <= self.init_std <= self.max_std:
            raise ValueError(f'init_std {self.init_std} outside [min_std, max_std]')
        if self.e_kl_limit is not None and self.e_kl_limit <= 0.0:
            raise ValueError(f'e_kl_limit must be > 0 or None; got {self.e_kl_limit}')
        if self.kl_coef < 0.0:
            raise ValueError(f'kl_coef must be >= 0; got {self.kl_coef}')
        if self.image_size < 0 or 0 < self.image_size < 16:
            raise ValueError(f'image_size must be 0 or >= 16; got {self.image_size}')
        if not 0.0 <= self.m_holdout < 1.0:
            raise ValueError(f'm_holdout must be in [0, 1); got {self.m_holdout}')
        if self.m_patience < 1:
            raise ValueError(f'm_patience must be >= 1; got {self.m_patience}')
        if self.m_buffer_size < self.batch_size:
            raise ValueError('m_buffer_size must be >= batch_size')

    @property
    def resolved_init_std(self) -> float:
        if self.init_std is not None:
            return float(self.init_std)
        if self.method == METHOD_LATENT:
            return INIT_STD_LATENT
        return trajectory_init_std(self.trajectory_basis)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k in ('hidden_sizes', 'cnn_channels', 'cnn_hidden_sizes'):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> 'EMConfig':
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f'unknown EMConfig fields: {sorted(unknown)}')
        return cls(**d)


def trajectory_init_std(basis: int = 0) -> float:
    """The baseline's initial std: INIT_STD_TRAJECTORY per velocity for 'white' (basis 0); for
    'rbf<K>' the weight std that gives each joint's displacement the same spread
    (em_trainer.actions.displacement_matched_std)."""
    if basis == 0:
        return INIT_STD_TRAJECTORY
    return displacement_matched_std(basis, INIT_STD_TRAJECTORY)


def m_step_updates(config: EMConfig) -> int:
    """Adam steps of one M-step round once the M-step buffer is full: m_epochs x the
    minibatches of m_buffer_size scenes (the last one may be smaller)."""
    return config.m_epochs * -(-config.m_buffer_size // config.m_minibatch)


# Named EM configurations (the TrainPolicy goal's ``em_config``, train_policy --em-config):
# EM_CONFIG_TUNED, EM_CONFIG_FAST, EM_CONFIG_PAPER and EM_CONFIG_DEFAULT are named in
# latent_policy_common.graph_contract (the run-name rule); the others below.
# 'fast': pi_theta's input and M-step epochs (docs/performance.md, bench/bench_em_equivalence.py)
FAST_IMAGE_SIZE = 32
FAST_M_EPOCHS = 8
# Faithful EM one change at a time (issue 23): each of the paper's differences from the tuned
# defaults alone, then all of eqs. (5)/(6) with the defaults' number of M-step updates;
# 'paper' (v1's faithful EM) differs from 'paper_same_m_updates' only in the M-step's updates.
EM_CONFIG_KL_WEIGHT_1 = 'kl_weight_1'
EM_CONFIG_RAW_ADVANTAGE = 'raw_advantage'
EM_CONFIG_NO_TRUST_REGION = 'no_trust_region'
EM_CONFIG_BATCH_M_STEP = 'batch_m_step'
EM_CONFIG_PAPER_SAME_M_UPDATES = 'paper_same_m_updates'
EM_CONFIGS = (EM_CONFIG_TUNED, EM_CONFIG_FAST, EM_CONFIG_PAPER, EM_CONFIG_KL_WEIGHT_1,
              EM_CONFIG_RAW_ADVANTAGE, EM_CONFIG_NO_TRUST_REGION, EM_CONFIG_BATCH_M_STEP,
              EM_CONFIG_PAPER_SAME_M_UPDATES)
"""The named configurations; besides them a trajectory-space baseline kind 'rbf<K>'
(em_trainer.actions.basis_of_kind) is an em_config too (the tuned defaults, K basis weights
per joint)."""

# eq. (5) as written, each difference from the tuned defaults on its own
_EQ5_CHANGES = {EM_CONFIG_KL_WEIGHT_1: {'kl_coef': 1.0},
                EM_CONFIG_RAW_ADVANTAGE: {'normalize_advantages': False},
                EM_CONFIG_NO_TRUST_REGION: {'e_kl_limit': None}}


def _tuned_buffer(batch_size: int) -> int:
    # the M-step buffer holds at least the current batch (m_buffer_size >= batch_size)
    return max(TUNED_M_BUFFER_SIZE, int(batch_size))


def _batch_m_step(batch_size: int, same_updates: bool) -> dict[str, Any]:
    """Eq. (6) on the current batch only (Algorithm 1); ``same_updates``: with m_epochs raised
    so that the M-step makes as many Adam steps as the tuned one with its buffer full (96 at
    N = 48: 96 epochs of one minibatch instead of 12 epochs of 8), else the default 12 epochs
    (12 steps at N <= 64: v1's 'paper')."""
    out: dict[str, Any] = {'m_buffer_size': int(batch_size)}
    if same_updates:
        d = EMConfig()
        tuned = d.m_epochs * -(-_tuned_buffer(batch_size) // d.m_minibatch)
        per_epoch = -(-int(batch_size) // d.m_minibatch)
        out['m_epochs'] = max(1, round(tuned / per_epoch))
    return out


def em_config_overrides(name: str, batch_size: int) -> dict[str, Any]:
    """EMConfig field overrides of a named configuration.

    - ``''``: EM_CONFIG_DEFAULT.
    - ``'tuned'``: the EMConfig defaults, tuned on the grid models of the pybullet task
      (kl_coef 0.5, standardised advantages, a hard 1-nat E-step trust region, a 512-scene
      M-step buffer, or the batch when it is larger; bench/bench_em.py).  The study's
      committed results come from it.
    - ``'fast'``: 'tuned' with pi_theta on FAST_IMAGE_SIZE (32) pixel images and
      FAST_M_EPOCHS (8) M-step epochs: fewer and cheaper M-step minibatches, 2.7-2.8x the
      episodes per second, but NOT equivalent to 'tuned' by bench/bench_em_equivalence.py
      (lower labels on VAE5 and GAN5; docs/performance.md, "EM iterations"): not a default.
    - ``'paper'``: eqs. (5) and (6) as written: KL weight 1, raw advantage A = r - V(z), no
      hard trust region (the KL term of eq. (5) is the only one), and an M-step on the
      current batch only (Algorithm 1), with the default 12 epochs (so 12 Adam steps per
      iteration at N <= 64 against the tuned 96: two changes at once, v1's faithful EM).
    - one change at a time: ``'kl_weight_1'`` (kl_coef 1), ``'raw_advantage'`` (no
      standardisation), ``'no_trust_region'`` (e_kl_limit None), ``'batch_m_step'`` (the M-step
      on the current batch with the tuned number of Adam steps), and
      ``'paper_same_m_updates'``: all four, i.e. eqs. (5)/(6) as written with the tuned number
      of M-step updates ('paper' minus the fewer updates).
    - ``'rbf<K>'``: the tuned defaults with the trajectory-space baseline's action made K
      radial-basis weights per joint (trajectory_basis K; method trajectory_space only).
    """
    if name == '':
        name = EM_CONFIG_DEFAULT
    tuned: dict[str, Any] = ({'m_buffer_size': int(batch_size)}
                             if batch_size > TUNED_M_BUFFER_SIZE else {})
    if name == EM_CONFIG_TUNED:
        return tuned
    if name == EM_CONFIG_FAST:
        return {**tuned, 'image_size': FAST_IMAGE_SIZE, 'm_epochs': FAST_M_EPOCHS}
    if name == EM_CONFIG_PAPER:
        return {'kl_coef': 1.0, 'normalize_advantages': False, 'e_kl_limit': None,
                'm_buffer_size': int(batch_size)}
    if name in _EQ5_CHANGES:
        return {**tuned, **_EQ5_CHANGES[name]}
    if name == EM_CONFIG_BATCH_M_STEP:
        return _batch_m_step(batch_size, True)
    if name == EM_CONFIG_PAPER_SAME_M_UPDATES:
        return {k: v for change in _EQ5_CHANGES.values() for k, v in change.items()} | (
            _batch_m_step(batch_size, True))
    try:
        basis = basis_of_kind(name)
    except ValueError:
        basis = 0
    if basis:  # 'rbf<K>' ('white' is the default, '' or 'tuned')
        return {**tuned, 'trajectory_basis': basis}
    raise ValueError(f'unknown em_config {name!r}; expected one of {EM_CONFIGS} or a '
                     "baseline kind 'rbf<K>'")


@dataclass
class IterationLog:
    """Per-iteration figures (one line of log.jsonl; what the node sends as feedback)."""

    iteration: int
    episodes: int  # cumulative episodes after this iteration
    batch_size: int
    mean_reward: float
    max_reward: float
    min_reward: float
    success_rate: float
    advantage_std: float  # std of r - V(z) before normalisation
    kl_q_pi_start: float  # KL(q_phi || pi_theta) on the batch before the E-step
    kl_e_step: float  # KL(q_phi || pi_theta_sampling) after the E-step (trust region used)
    kl_m_step: float  # KL(q_phi || pi_theta) on the batch after the M-step (eq. 6 residual)
    e_loss: float  # eq. (5) loss (negated objective) on the full batch after the E-step
    e_surrogate: float  # E[q/pi A] after the E-step
    ratio_max: float  # max importance ratio q/pi after the E-step
    e_epochs_done: int  # E-step epochs accepted (< e_epochs when the trust region stopped it)
    m_loss: float  # mean eq. (6) KL over the M-step buffer after the M-step
    value_loss: float  # MSE of V on the batch after its update
    pi_std: float  # mean std of pi_theta after the M-step
    q_std: float  # mean std of q_phi after the E-step
    wall_s: float  # compute time of the iteration (not deterministic)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class EpisodeBatch:
    """Per-episode data of one iteration (the node publishes one Episode message per row)."""

    iteration: int
    first_index: int  # index of row 0 within the iteration (always 0: one batch per iteration)
    episodes_before: int  # cumulative episodes before this batch
    scene_seeds: np.ndarray  # (N,) uint64
    images: np.ndarray  # (N, H, W, 3) uint8, as returned by the environment
    task_states: np.ndarray  # (N, 3) z_i
    latent_actions: np.ndarray  # (N, Na) alpha_i = squash(u_i); (N, 0) for the baseline
    trajectories: np.ndarray  # (N, 7, 79) float32
    end_states: np.ndarray  # (N, 6)
    rewards: np.ndarray  # (N,)
    success: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return int(self.rewards.shape[0])


def scene_seeds(seed: int, iteration: int, n: int) -> np.ndarray:
    """The N scene seeds (uint64) of one training iteration."""
    return seed_words(seed, 'em_scenes', iteration, n=n, dtype=np.uint64)


def evaluation_seeds(seed: int, n: int, index: int = 0) -> np.ndarray:
    """Scene seeds for evaluation, from a stream disjoint from the training scenes."""
    return seed_words(seed, 'em_evaluation', index, n=n, dtype=np.uint64)


def _minibatches(n: int, size: int, generator: torch.Generator):
    perm = torch.randperm(n, generator=generator)
    for start in range(0, n, size):
        yield perm[start:start + size]


# --- losses (eqs. 5, 6) ---------------------------------------------------------------------

def e_step_loss(q_mean: torch.Tensor, q_log_std: torch.Tensor, actions: torch.Tensor,
                logp_old: torch.Tensor, advantages: torch.Tensor, pi_mean: torch.Tensor,
                pi_log_std: torch.Tensor, kl_coef: float = 1.0
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Negated eq. (5): -mean_i[q(u_i|z_i) / pi(u_i|s_i) A_i - kl_coef KL(q(.|z_i) || pi(.|s_i))].

    ``logp_old`` = log pi(u_i | s_i) of the policy that sampled u_i; ``pi_mean``/``pi_log_std``
    parametrise the pi of the KL term (both held constant).
    """
    logq = diag_gaussian_log_prob(actions, q_mean, q_log_std)
    ratio = torch.exp((logq - logp_old).clamp(max=_LOG_RATIO_MAX))
    surrogate = (ratio * advantages).mean()
    kl = diag_gaussian_kl(q_mean, q_log_std, pi_mean, pi_log_std).mean()
    loss = -(surrogate - kl_coef * kl)
    return loss, {'surrogate': surrogate.detach(), 'kl': kl.detach(),
                  'ratio_max': ratio.detach().max()}


def m_step_loss(q_mean: torch.Tensor, q_log_std: torch.Tensor, pi_mean: torch.Tensor,
                pi_log_std: torch.Tensor) -> torch.Tensor:
    """Eq. (6): mean_i KL(q_phi(.|z_i) || pi_theta(.|s_i)), q held constant."""
    return diag_gaussian_kl(q_mean.detach(), q_log_std.detach(), pi_mean, pi_log_std).mean()


def value_loss(predicted: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
    """Mean squared error of V(z) against the observed terminal rewards."""
    return F.mse_loss(predicted, rewards)


# --- steps ----------------------------------------------------------------------------------

def e_step(q: VariationalPolicy, optimizer: torch.optim.Optimizer, z: torch.Tensor,
           actions: torch.Tensor, logp_old: torch.Tensor, advantages: torch.Tensor,
           pi_mean: torch.Tensor, pi_log_std: torch.Tensor, config: EMConfig,
           generator: torch.Generator) -> dict[str, float]:
    """Update q_phi by ``config.e_epochs`` minibatch epochs of Adam on eq. (5)."""
    n = z.shape[0]

    def full_batch():
        with torch.no_grad():
            qm, qs = q(z)
            loss, info = e_step_loss(qm, qs, actions, logp_old, advantages, pi_mean,
                                     pi_log_std, config.kl_coef)
        return float(loss), info, qs

    epochs = 0
    for _ in range(config.e_epochs):
        if config.e_kl_limit is not None:
            saved = (copy.deepcopy(q.state_dict()), copy.deepcopy(optimizer.state_dict()))
        for idx in _minibatches(n, config.e_minibatch, generator):
            qm, qs = q(z[idx])
            loss, _ = e_step_loss(qm, qs, actions[idx], logp_old[idx], advantages[idx],
                                  pi_mean[idx], pi_log_std[idx], config.kl_coef)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        if config.e_kl_limit is not None:
            _, info_now, _ = full_batch()
            if not float(info_now['kl']) <= config.e_kl_limit:
                q.load_state_dict(saved[0])
                optimizer.load_state_dict(saved[1])
                break
        epochs += 1
    loss, info, qs = full_batch()
    return {'e_loss': loss, 'e_surrogate': float(info['surrogate']),
            'kl_e_step': float(info['kl']), 'ratio_max': float(info['ratio_max']),
            'q_std': float(qs.exp().mean()), 'e_epochs_done': epochs}


def m_step(pi: ImagePolicy, optimizer: torch.optim.Optimizer, images: torch.Tensor,
           q_mean: torch.Tensor, q_log_std: torch.Tensor, config: EMConfig,
           generator: torch.Generator) -> dict[str, float]:
    """Update pi_theta by ``config.m_epochs`` minibatch epochs of Adam on eq. (6).

    The images are scaled once for all epochs (ImagePolicy.scale is elementwise: the same
    minibatch inputs, bit for bit, as scaling each minibatch).
    """
    n = images.shape[0]
    scaled = pi.scale(images)
    if config.m_holdout > 0.0 and n >= 2:
        return _m_step_early_stopped(pi, optimizer, scaled, q_mean, q_log_std, config, generator)
    total, count = 0.0, 0
    for _ in range(config.m_epochs):
        total, count = 0.0, 0
        for idx in _minibatches(n, config.m_minibatch, generator):
            total, count = _m_minibatch(pi, optimizer, scaled[idx], q_mean[idx],
                                        q_log_std[idx], total, count)
    return {'m_loss': total / max(count, 1), 'm_epochs_done': config.m_epochs}


def _m_minibatch(pi: ImagePolicy, optimizer: torch.optim.Optimizer, scaled: torch.Tensor,
                 q_mean: torch.Tensor, q_log_std: torch.Tensor, total: float, count: int
                 ) -> tuple[float, int]:
    """One Adam step on eq. (6); the running (loss sum, count) of the epoch."""
    pm, ps = pi.forward_scaled(scaled)
    loss = m_step_loss(q_mean, q_log_std, pm, ps)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return total + float(loss.detach()) * scaled.shape[0], count + scaled.shape[0]


def _m_step_early_stopped(pi: ImagePolicy, optimizer: torch.optim.Optimizer,
                          scaled: torch.Tensor, q_mean: torch.Tensor, q_log_std: torch.Tensor,
                          config: EMConfig, generator: torch.Generator) -> dict[str, float]:
    """The M-step with early stopping on a held-out part of the buffer (EMConfig.m_holdout)."""
    n = scaled.shape[0]
    perm = torch.randperm(n, generator=generator)
    n_val = min(n - 1, max(1, round(n * config.m_holdout)))
    val, fit = perm[:n_val], perm[n_val:]

    def held_out() -> float:
        with torch.no_grad():
            pm, ps = pi.forward_scaled(scaled[val])
            return float(m_step_loss(q_mean[val], q_log_std[val], pm, ps))

    def weights() -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in pi.state_dict().items()}

    best, best_state, since, done = held_out(), weights(), 0, 0
    total, count = 0.0, 0
    for _ in range(config.m_epochs):
        total, count = 0.0, 0
        for j in _minibatches(fit.shape[0], config.m_minibatch, generator):
            idx = fit[j]
            total, count = _m_minibatch(pi, optimizer, scaled[idx], q_mean[idx],
                                        q_log_std[idx], total, count)
        done += 1
        loss = held_out()
        if loss < best:
            best, best_state, since = loss, weights(), 0
        else:
            since += 1
            if since >= config.m_patience:
                break
    pi.load_state_dict(best_state)  # the best epoch's, or the start's when none improved
    return {'m_loss': total / max(count, 1), 'm_epochs_done': done, 'm_holdout_loss': best}


def value_update(value: ValueFunction, optimizer: torch.optim.Optimizer, z: torch.Tensor,
                 rewards: torch.Tensor, config: EMConfig,
                 generator: torch.Generator) -> dict[str, float]:
    """Regress V(z) on the batch's rewards (Algorithm 1, step 7)."""
    n = z.shape[0]
    for _ in range(config.value_epochs):
        for idx in _minibatches(n, config.value_minibatch, generator):
            loss = value_loss(value(z[idx]), rewards[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    with torch.no_grad():
        return {'value_loss': float(value_loss(value(z), rewards))}


def downscale_images(images: np.ndarray, size: int) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> uint8 tensor (N, size, size, 3) by area averaging (0: unchanged)."""
    t = torch.from_numpy(np.ascontiguousarray(images))
    if size == 0 or (t.shape[1] == size and t.shape[2] == size):
        return t
    x = t.permute(0, 3, 1, 2).to(torch.float32)
    x = F.interpolate(x, size=(size, size), mode='area')
    return x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous()


def make_action_space(config: EMConfig):
    if config.method == METHOD_TRAJECTORY_SPACE:
        return TrajectoryActionSpace(config.trajectory_basis)
    return LatentActionSpace(config.latent_dim, config.prior, config.action_squash)


class _Rollout(NamedTuple):
    """One iteration's episodes (Algorithm 1, steps 1-4) as the E-, M- and value steps use them."""

    images: torch.Tensor  # s_i, downscaled to config.image_size (uint8)
    z: torch.Tensor  # task states z_i (float32)
    u: torch.Tensor  # pre-squash actions u_i drawn from pi_theta
    logp_old: torch.Tensor  # log pi_theta(u_i | s_i) of the sampling policy
    pi_mean: torch.Tensor  # pi_theta(.|s_i) that drew u_i: mean
    pi_log_std: torch.Tensor  # and log std
    rewards: torch.Tensor  # r_i (float32)
    rewards_np: np.ndarray  # r_i as the environment returned them
    success_np: np.ndarray  # (N,) bool


class EMTrainer:
    """Algorithm 1 over an :class:`Environment`; state is saved/restored with state_dict()."""

    CHECKPOINT_FORMAT = 1

    def __init__(self, env: Environment, config: EMConfig) -> None:
        self.env = env
        self.config = config
        self.action_space = make_action_space(config)
        if config.method == METHOD_LATENT:
            resolve_squash(config.prior, config.action_squash)
        dim = self.action_space.dim
        log_std = float(np.log(config.resolved_init_std))
        bounds = dict(min_log_std=float(np.log(config.min_std)),
                      max_log_std=float(np.log(config.max_std)))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.pi = ImagePolicy(dim, config.cnn_channels, config.cnn_hidden_sizes,
                                  init_log_std=log_std, **bounds)
            self.q = VariationalPolicy(dim, config.hidden_sizes, init_log_std=log_std, **bounds)
            self.value = ValueFunction(config.hidden_sizes)
        self.opt_pi = torch.optim.Adam(self.pi.parameters(), lr=config.m_lr)
        self.opt_q = torch.optim.Adam(self.q.parameters(), lr=config.e_lr)
        self.opt_value = torch.optim.Adam(self.value.parameters(), lr=config.value_lr)
        self.iteration = 0  # iterations completed = index of the next one
        self.episodes = 0
        self.logs: list[IterationLog] = []
        self._buffer_images: Optional[torch.Tensor] = None
        self._buffer_z: Optional[torch.Tensor] = None

    # --- one iteration ----------------------------------------------------------------------
    def run_iteration(self, on_episodes: Optional[Callable[[EpisodeBatch], None]] = None
                      ) -> IterationLog:
        """One pass of Algorithm 1's outer loop (steps 1-7, module docstring); ``on_episodes``
        gets the batch's episodes as soon as their rewards are known."""
        cfg, it = self.config, self.iteration
        t0 = time.perf_counter()
        n = cfg.batch_size
        b = self._rollout(it, n, on_episodes)  # Algorithm 1, steps 1-4

        # The advantages A = r - V(z) of eq. (5) (V on the task state: Appendix A), and
        # KL(q_phi || pi_theta) before the E-step
        with torch.no_grad():
            adv = b.rewards - self.value(b.z)
            adv_std = float(adv.std()) if n > 1 else 0.0
            if cfg.normalize_advantages:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8) if n > 1 else adv * 0.0
            qm, qs = self.q(b.z)
            kl_start = float(diag_gaussian_kl(qm, qs, b.pi_mean, b.pi_log_std).mean())

        self._push_buffer(b.images, b.z)
        gen = torch_generator(cfg.seed, 'em_minibatch', it)
        kl_mean, kl_log_std = b.pi_mean, b.pi_log_std
        # Algorithm 1, inner "repeat": inner_rounds rounds of (E-step, M-step)
        for round_ in range(cfg.inner_rounds):
            if round_ > 0 and cfg.kl_reference == KL_REFERENCE_CURRENT:
                with torch.no_grad():
                    kl_mean, kl_log_std = self.pi(b.images)
            # Algorithm 1, step 5 (eq. 5, the TRPO form of eq. 4): E-step, update q_phi given
            # {s_i, alpha_i, r_i}
            e_info = e_step(self.q, self.opt_q, b.z, b.u, b.logp_old, adv, kl_mean, kl_log_std,
                            cfg, gen)
            # Algorithm 1, step 6 (eq. 6): M-step, update pi_theta given q_phi and the images
            # of the M-step buffer
            with torch.no_grad():
                target_mean, target_log_std = self.q(self._buffer_z)
            m_info = m_step(self.pi, self.opt_pi, self._buffer_images, target_mean,
                            target_log_std, cfg, gen)
        # Algorithm 1, step 7: update the value function V given {z_i, r_i}
        v_info = value_update(self.value, self.opt_value, b.z, b.rewards, cfg, gen)
        # The eq. (6) residual KL(q_phi || pi_theta) on this batch after the M-step
        with torch.no_grad():
            pm, ps = self.pi(b.images)
            qm, qs = self.q(b.z)
            kl_m = float(diag_gaussian_kl(qm, qs, pm, ps).mean())
        self.iteration += 1
        self.episodes += n
        log = IterationLog(
            iteration=it, episodes=self.episodes, batch_size=n,
            mean_reward=float(b.rewards_np.mean()), max_reward=float(b.rewards_np.max()),
            min_reward=float(b.rewards_np.min()), success_rate=float(b.success_np.mean()),
            advantage_std=adv_std, kl_q_pi_start=kl_start, kl_e_step=e_info['kl_e_step'],
            kl_m_step=kl_m, e_loss=e_info['e_loss'], e_surrogate=e_info['e_surrogate'],
            ratio_max=e_info['ratio_max'], e_epochs_done=e_info['e_epochs_done'],
            m_loss=m_info['m_loss'],
            value_loss=v_info['value_loss'], pi_std=float(ps.exp().mean()),
            q_std=e_info['q_std'], wall_s=time.perf_counter() - t0)
        self.logs.append(log)
        logger.info('iteration %d: episodes %d, mean reward %.4f, success %.3f, KL(q||pi) '
                    'E %.4f M %.4f', it, self.episodes, log.mean_reward, log.success_rate,
                    log.kl_e_step, log.kl_m_step)
        return log

    def _rollout(self, it: int, n: int,
                 on_episodes: Optional[Callable[[EpisodeBatch], None]]) -> _Rollout:
        """Algorithm 1, steps 1-4: N episodes of iteration ``it`` with actions from pi_theta."""
        cfg = self.config
        # Algorithm 1, step 1: sample states s_i ~ p(s) (N seeded scenes: image s_i, task z_i)
        seeds = scene_seeds(cfg.seed, it, n)
        images_raw, z_np = check_reset_output(*self.env.reset(seeds, True), n, True)
        images = downscale_images(images_raw, cfg.image_size)
        z = torch.from_numpy(z_np).to(torch.float32)

        # Algorithm 1, step 2: sample actions alpha_i ~ pi_theta(.|s_i) (Section 4.1: never
        # q_phi): u_i from the Gaussian pi_theta, alpha_i = squash(u_i) in step 3
        with torch.no_grad():
            pi_mean, pi_log_std = self.pi(images)
        rng = rng_for(cfg.seed, 'em_actions', it)
        eps = torch.from_numpy(rng.standard_normal((n, self.action_space.dim)).astype(np.float32))
        u = pi_mean + pi_log_std.exp() * eps
        logp_old = diag_gaussian_log_prob(u, pi_mean, pi_log_std)
        # Algorithm 1, step 3: generate motor actions tau_i <- g(alpha_i) (the trajectory-space
        # baseline: tau_i = u_i, clipped, and no alpha_i)
        alpha, traj = self.action_space.to_trajectories(u.numpy(), self.env.generate)
        # Algorithm 1, step 4: obtain the rewards r_i <- r(s_i, tau_i)
        end, rewards_np, success_np = check_execute_output(
            *self.env.execute(traj, z_np), n)
        if on_episodes is not None:
            on_episodes(EpisodeBatch(it, 0, self.episodes, seeds, images_raw, z_np, alpha, traj,
                                     end, rewards_np, success_np))
        rewards = torch.from_numpy(rewards_np).to(torch.float32)
        return _Rollout(images, z, u, logp_old, pi_mean, pi_log_std, rewards, rewards_np,
                        success_np)

    def _push_buffer(self, images: torch.Tensor, z: torch.Tensor) -> None:
        if self._buffer_images is None:
            self._buffer_images, self._buffer_z = images, z
        else:
            if self._buffer_images.shape[1:] != images.shape[1:]:
                raise ValueError(f'image size changed during the run: '
                                 f'{tuple(self._buffer_images.shape[1:])} -> '
                                 f'{tuple(images.shape[1:])}')
            self._buffer_images = torch.cat([self._buffer_images, images])
            self._buffer_z = torch.cat([self._buffer_z, z])
        keep = self.config.m_buffer_size
        self._buffer_images = self._buffer_images[-keep:].contiguous()
        self._buffer_z = self._buffer_z[-keep:].contiguous()

    def train(self, iterations: Optional[int] = None,
              on_iteration: Optional[Callable[[IterationLog], None]] = None,
              should_stop: Optional[Callable[[], bool]] = None,
              on_episodes: Optional[Callable[[EpisodeBatch], None]] = None
              ) -> list[IterationLog]:
        """Run until ``iterations`` (default config.iterations) are completed in total.

        ``should_stop`` is polled before each iteration (e.g. an action's cancel request).
        Returns the logs of the iterations run by this call.  No persistence: see
        :func:`em_trainer.runs.run_training`.
        """
        target = self.config.iterations if iterations is None else int(iterations)
        done = []
        while self.iteration < target:
            if should_stop is not None and should_stop():
                break
            log = self.run_iteration(on_episodes)
            done.append(log)
            if on_iteration is not None:
                on_iteration(log)
        return done

    # --- acting and evaluation ----------------------------------------------------------------
    def act(self, images: Optional[np.ndarray] = None, task_states: Optional[np.ndarray] = None,
            deterministic: bool = True, rng: Optional[np.random.Generator] = None
            ) -> tuple[np.ndarray, np.ndarray]:
        """Actions from pi_theta (images given) or q_phi (task states given).

        Returns ``(alpha (N, Na) -- (N, 0) for the baseline, trajectories (N, 7, 79))``.
        """
        if (images is None) == (task_states is None):
            raise ValueError('give exactly one of images (pi_theta) or task_states (q_phi)')
        with torch.no_grad():
            if images is not None:
                mean, log_std = self.pi(downscale_images(images, self.config.image_size))
            else:
                mean, log_std = self.q(torch.as_tensor(task_states, dtype=torch.float32))
        u = mean.numpy()
        if not deterministic:
            if rng is None:
                raise ValueError('stochastic actions need an explicit rng')
            u = u + np.exp(log_std.numpy()) * rng.standard_normal(u.shape).astype(np.float32)
        return self.action_space.to_trajectories(u, self.env.generate)

    def evaluate(self, seeds: np.ndarray, policy: str = 'image',
                 deterministic: bool = True, rng: Optional[np.random.Generator] = None
                 ) -> dict[str, Any]:
        """Mean reward / success of pi_theta from images ('image') or q_phi from z ('variational')
        on the scenes of ``seeds`` (use :func:`evaluation_seeds` for held-out scenes)."""
        if policy not in ('image', 'variational'):
            raise ValueError(f"policy must be 'image' or 'variational'; got {policy!r}")
        seeds = np.asarray(seeds, dtype=np.uint64)
        render = policy == 'image'
        images, z = check_reset_output(*self.env.reset(seeds, render), len(seeds), render)
        if render:
            _, traj = self.act(images=images, deterministic=deterministic, rng=rng)
        else:
            _, traj = self.act(task_states=z, deterministic=deterministic, rng=rng)
        _, rewards, success = check_execute_output(*self.env.execute(traj, z), len(seeds))
        return {'mean_reward': float(rewards.mean()), 'success_rate': float(success.mean()),
                'rewards': rewards}

    # --- persistence ------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue the run exactly (loads with weights_only=True)."""
        empty = torch.zeros(0)
        return {
            'format': self.CHECKPOINT_FORMAT,
            'config': self.config.to_dict(),
            'iteration': self.iteration,
            'episodes': self.episodes,
            'pi': self.pi.state_dict(), 'q': self.q.state_dict(),
            'value': self.value.state_dict(),
            'opt_pi': self.opt_pi.state_dict(), 'opt_q': self.opt_q.state_dict(),
            'opt_value': self.opt_value.state_dict(),
            'buffer_images': empty if self._buffer_images is None else self._buffer_images,
            'buffer_z': empty if self._buffer_z is None else self._buffer_z,
            'logs': [log.as_dict() for log in self.logs],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get('format') != self.CHECKPOINT_FORMAT:
            raise ValueError(f"unsupported checkpoint format {state.get('format')!r}")
        self.pi.load_state_dict(state['pi'])
        self.q.load_state_dict(state['q'])
        self.value.load_state_dict(state['value'])
        self.opt_pi.load_state_dict(state['opt_pi'])
        self.opt_q.load_state_dict(state['opt_q'])
        self.opt_value.load_state_dict(state['opt_value'])
        self.iteration = int(state['iteration'])
        self.episodes = int(state['episodes'])
        bi, bz = state['buffer_images'], state['buffer_z']
        self._buffer_images = None if bi.numel() == 0 else bi
        self._buffer_z = None if bz.numel() == 0 else bz
        self.logs = [IterationLog(**d) for d in state['logs']]


def episodes_to_target(logs: list[IterationLog], target: float) -> int:
    """Cumulative episodes after the first iteration whose mean reward >= target; -1 if none."""
    for log in logs:
        if log.mean_reward >= target:
            return log.episodes
    return -1


def summarize(logs: list[IterationLog], target: float) -> dict[str, Any]:
    """The TrainPolicy result fields from a run's logs."""
    means = [log.mean_reward for log in logs]
    return {
        'max_average_reward': max(means) if means else float('nan'),
        'mean_rewards': means,
        'success_rates': [log.success_rate for log in logs],
        'episodes': [log.episodes for log in logs],
        'episodes_to_target': episodes_to_target(logs, target),
        'iterations_completed': len(logs),
    }


__all__ = ['EMConfig', 'EMTrainer', 'EpisodeBatch', 'IterationLog', 'e_step', 'e_step_loss',
           'em_config_overrides', 'episodes_to_target', 'evaluation_seeds', 'm_step',
           'm_step_loss', 'm_step_updates', 'scene_seeds', 'summarize', 'trajectory_init_std',
           'value_loss', 'value_update']
