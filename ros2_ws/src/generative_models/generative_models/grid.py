"""The model grid of the paper (Tables 1 and 2) and the training profiles.

``ModelSpec`` says *which* model (family, latent size, KL threshold or lambda); ``TrainConfig``
says *how* it is trained (epochs, learning rate, batch size, beta schedule rate, ...).
The ids VAE1..VAE9 and GAN1..GAN9 follow the paper's table order: latent size Na in
(2, 3, 6) outer, the KL threshold (1.5, 2.5, 3.5) or lambda (0.1, 1.5, 3.5) inner.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
import re
from typing import Any

from latent_policy_common import contracts

FAMILY_VAE = 'vae'
FAMILY_INFOGAN = 'infogan'
FAMILIES = (FAMILY_VAE, FAMILY_INFOGAN)
FAMILY_PRIOR = {FAMILY_VAE: contracts.PRIOR_NORMAL, FAMILY_INFOGAN: contracts.PRIOR_UNIFORM}

PAPER_LATENT_DIMS = (2, 3, 6)
PAPER_KL_THRESHOLDS = (1.5, 2.5, 3.5)  # Section 6.2, Table 1
PAPER_LAMBDAS = (0.1, 1.5, 3.5)  # Section 6.2, Table 2

_ID_RE = re.compile(r'^[A-Za-z0-9][A-Za-z0-9_.\-]*$')


@dataclass(frozen=True)
class ModelSpec:
    """Identity of one generative model."""

    model_id: str
    """Stable id, also the folder name under models/ (e.g. 'VAE4', 'GAN7')."""
    family: str
    """'vae' (beta-VAE, eq. 7) or 'infogan' (eq. 9)."""
    latent_dim: int
    """N_alpha, the latent size."""
    kl_threshold: float | None = None
    """beta-VAE only: beta rises until the KL term drops below this value (Section 6.2)."""
    info_lambda: float | None = None
    """InfoGAN only: weight lambda of the mutual-information term of eq. 9."""

    def __post_init__(self):
        if not _ID_RE.match(self.model_id or ''):
            raise ValueError(f'model_id {self.model_id!r} must be a non-empty folder-safe name '
                             '(letters, digits, _ . -)')
        if self.family not in FAMILIES:
            raise ValueError(f'unknown family {self.family!r}; expected one of {FAMILIES}')
        if int(self.latent_dim) != self.latent_dim or self.latent_dim < 1:
            raise ValueError(f'latent_dim must be a positive integer, got {self.latent_dim!r}')
        if self.family == FAMILY_VAE:
            if self.kl_threshold is None or not self.kl_threshold > 0:
                raise ValueError('a beta-VAE needs kl_threshold > 0 '
                                 f'(paper: {PAPER_KL_THRESHOLDS}); got {self.kl_threshold!r}')
            if self.info_lambda is not None:
                raise ValueError('info_lambda is an InfoGAN parameter; a beta-VAE has none')
        else:
            if self.info_lambda is None or not self.info_lambda >= 0:
                raise ValueError('an InfoGAN needs info_lambda >= 0 '
                                 f'(paper: {PAPER_LAMBDAS}); got {self.info_lambda!r}')
            if self.kl_threshold is not None:
                raise ValueError('kl_threshold is a beta-VAE parameter; an InfoGAN has none')

    @property
    def prior(self) -> str:
        """contracts.PRIOR_NORMAL for beta-VAEs, contracts.PRIOR_UNIFORM for InfoGANs."""
        return FAMILY_PRIOR[self.family]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelSpec:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def _paper_grid() -> tuple[ModelSpec, ...]:
    specs = []
    for family, prefix, values in ((FAMILY_VAE, 'VAE', PAPER_KL_THRESHOLDS),
                                   (FAMILY_INFOGAN, 'GAN', PAPER_LAMBDAS)):
        k = 0
        for na in PAPER_LATENT_DIMS:
            for v in values:
                k += 1
                extra = ({'kl_threshold': v} if family == FAMILY_VAE else {'info_lambda': v})
                specs.append(ModelSpec(f'{prefix}{k}', family, na, **extra))
    return tuple(specs)


PAPER_GRID: tuple[ModelSpec, ...] = _paper_grid()
"""The paper's 9 beta-VAEs (Table 1) and 9 InfoGANs (Table 2), in table order."""

QUICK_IDS = ('VAE1', 'VAE5', 'VAE9', 'GAN1', 'GAN5', 'GAN9')
"""The quick profile's subset: the grid's diagonal, so every Na and every threshold / lambda
appears once per family."""

_BY_ID = {s.model_id: s for s in PAPER_GRID}


def get_spec(model_id: str) -> ModelSpec:
    """The grid spec with id ``model_id`` (case-insensitive, e.g. 'vae4' -> VAE4)."""
    spec = _BY_ID.get(str(model_id).upper())
    if spec is None:
        raise ValueError(f'unknown grid id {model_id!r}; expected one of {sorted(_BY_ID)}')
    return spec


def grid(profile: str) -> tuple[ModelSpec, ...]:
    """The specs a profile trains: all 18 for 'paper' and 'study', QUICK_IDS for 'quick'."""
    if profile in ('paper', 'study', 'study_v2'):
        return PAPER_GRID
    if profile == 'quick':
        return tuple(_BY_ID[i] for i in QUICK_IDS)
    raise ValueError(f'unknown profile {profile!r}; expected one of {tuple(PROFILES)}')


def make_spec(family: str, latent_dim: int, kl_threshold: float | None = None,
              info_lambda: float | None = None, model_id: str | None = None) -> ModelSpec:
    """An explicit (non-grid) spec; the default id says what it is, e.g. 'vae_na3_kl1.5'."""
    if model_id is None:
        tag = f'kl{kl_threshold:g}' if family == FAMILY_VAE else f'lambda{info_lambda:g}'
        model_id = f'{family}_na{latent_dim}_{tag}'
    return ModelSpec(model_id, family, latent_dim, kl_threshold, info_lambda)


Q_OPTIMIZERS = ('discriminator', 'generator')
"""TrainConfig.q_optimizer values: v1's, then the authors'."""


@dataclass(frozen=True)
class TrainConfig:
    """How a model is trained (one per family and profile; override fields with replace())."""

    epochs: int
    """Passes over the data set (paper: 10000 for VAEs, 1000 for InfoGANs, Appendix C)."""
    lr: float
    """Adam learning rate (paper: 1e-4 VAE; 2e-4 for InfoGAN's G and D)."""
    batch_size: int = 256
    """Mini-batch size (not given in the paper)."""
    beta_start: float = 1e-5
    """beta-VAE: beta after the first epoch whose mean KL is above the threshold."""
    beta_growth: float = 1.1
    """beta-VAE: factor on beta after every further epoch with KL above the threshold."""
    adam_betas: tuple[float, float] = (0.9, 0.999)
    """Adam (beta1, beta2); InfoGAN uses the usual GAN choice (0.5, 0.999)."""
    checkpoint_every: int = 10
    """Write the resumable checkpoint every this many epochs (and always at the end)."""
    generator_dropout: float = 0.0
    """InfoGAN: dropout rate after each hidden ReLU of the generator while training (the
    authors' code: 0.3; Table 7 lists none).  Sampling runs in eval mode, without it."""
    generator_smoothing: int = 0
    """InfoGAN: moving-average window (steps, odd) on the generator's output along time, in
    training and sampling (architectures.Generator.set_smoothing); 0: none (v1).  The authors'
    evaluation smoothed InfoGAN samples by a 20-step moving average after the fact
    (``gan_smooth = 'res_gan20'``); here the generator is trained through the smoothing
    (GAN5 on the human-planner data, 20 epochs: no nearer the data, docs/infogan_diagnosis.md)."""
    sample_smoothing: int = 0
    """InfoGAN: moving-average window (steps, odd) on the raw trajectories along time, applied
    to the trained generator's samples only (load_model), not in training; 0: none (v1).  The
    authors' evaluation smoothed InfoGAN samples by a 20-step moving average before
    precision/recall (``gan_smooth = 'res_gan20'``, docs/infogan_diagnosis.md); here the
    smoothing is part of the model a user loads, so the trajectories evaluated, searched by EM
    and executed are the same ones.  Study v2: 21 (the nearest centred window)."""
    q_optimizer: str = 'discriminator'
    """InfoGAN: which optimiser trains the Q head.  'discriminator' (study v1): the D step
    minimises m_loss + i_loss over the whole DiscriminatorQ, so the information term also
    trains the body D shares with Q.  'generator' (the authors' code, InfoGAN_yumi.py:
    ``G_params = Gnet + Qnet``, ``D_params = Snet + Dnet``): the D step trains the shared body
    and the D head on the D loss alone, and the G step trains the generator and the Q head on
    g_loss + i_loss."""
    d_loss_sum: bool = False
    """InfoGAN: D minimises the *sum* of its real and fake BCE terms (the authors'
    ``total_d_loss``) instead of their mean (v1); the logged m_loss follows."""
    grad_clip: float = 0.0
    """InfoGAN: clip the gradient norm of each trained part (generator, shared body, D head,
    Q head) to this before every step (the authors' code: 100); 0: no clipping (v1)."""
    instance_noise: float = 0.0
    """InfoGAN: standard deviation of Gaussian noise added to every input of D (real and
    generated, scaled data) in both steps (instance noise, Sonderby et al. 2017, arXiv
    1610.04490); 0: none (v1)."""
    data_scaling: str = 'element'
    """InfoGAN: how the data are mapped to [-1, 1] (infogan.MinMaxScaler.fit): 'element'
    (v1: each of the 553 elements by its own range) or 'global' (one range for all, the raw
    geometry that precision/recall measures)."""
    d_steps: int = 1
    """InfoGAN: D steps per G step, each on its own real mini-batch (an epoch then makes
    len(batches) // d_steps G steps)."""

    def __post_init__(self):
        for name in ('epochs', 'batch_size', 'checkpoint_every'):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f'{name} must be a positive integer, got {v!r}')
        if not self.lr > 0:
            raise ValueError(f'lr must be > 0, got {self.lr!r}')
        if not self.beta_start > 0:
            raise ValueError(f'beta_start must be > 0, got {self.beta_start!r}')
        if not self.beta_growth >= 1.0:
            raise ValueError(f'beta_growth must be >= 1, got {self.beta_growth!r}')
        if self.q_optimizer not in Q_OPTIMIZERS:
            raise ValueError(f'q_optimizer must be one of {Q_OPTIMIZERS}, got '
                             f'{self.q_optimizer!r}')
        for name in ('generator_smoothing', 'sample_smoothing'):
            v = getattr(self, name)
            if int(v) != v or v < 0 or (v > 1 and v % 2 == 0):
                raise ValueError(f'{name} must be 0, 1 or odd, got {v!r}')
        if self.generator_smoothing > 1 and self.sample_smoothing > 1:
            raise ValueError('generator_smoothing and sample_smoothing exclude each other (the '
                             'first smooths in training too)')
        if self.data_scaling not in ('element', 'global'):
            raise ValueError("data_scaling must be 'element' or 'global', got "
                             f'{self.data_scaling!r}')
        if not self.instance_noise >= 0.0:
            raise ValueError(f'instance_noise must be >= 0, got {self.instance_noise!r}')
        if not self.grad_clip >= 0.0:
            raise ValueError(f'grad_clip must be >= 0 (0: off), got {self.grad_clip!r}')
        if int(self.d_steps) != self.d_steps or self.d_steps < 1:
            raise ValueError(f'd_steps must be a positive integer, got {self.d_steps!r}')
        if not 0.0 <= self.generator_dropout < 1.0:
            raise ValueError('generator_dropout must be in [0, 1), got '
                             f'{self.generator_dropout!r}')
        object.__setattr__(self, 'adam_betas', tuple(float(b) for b in self.adam_betas))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d['adam_betas'] = list(self.adam_betas)
        return d

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with the given fields changed; None values are ignored."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


# beta schedule rates (vae.BetaSchedule): beta starts at beta_start = 1e-5 and grows by up to
# beta_growth per epoch while the KL is above the threshold.  Paper profile: 1.01 per epoch
# (1e-5 -> 1e-3 in ~460 of its 10000 epochs; slow, so the KL follows beta).  Quick profile
# (150 epochs, lr 1e-3, a few thousand demonstrations): 1.1 per epoch; on 2000 synthetic
# demonstrations VAE4/5/6 freeze at epochs 45-60 and hold KL 1.48 / 2.31 / 3.14 (1.2 per epoch
# overshoots: KL 1.93 for threshold 2.5).  Smaller data sets need more epochs per freeze.
# The quick VAE lr is 1e-3, 10x the paper's, so that 150 epochs converge.
PROFILES: dict[str, dict[str, TrainConfig]] = {
    'paper': {
        FAMILY_VAE: TrainConfig(epochs=10000, lr=1e-4, beta_growth=1.01, checkpoint_every=100),
        FAMILY_INFOGAN: TrainConfig(epochs=1000, lr=2e-4, adam_betas=(0.5, 0.999),
                                    checkpoint_every=20),
    },
    # Study profile (all 18 models on 15750 demonstrations within the 3-hour study on 2 CPU
    # cores), from probe runs on the study's data set: VAE1 (N_alpha 2, threshold 1.5, the
    # slowest to reach its threshold) froze beta at epoch 74 with lr 1e-3 and growth 1.1 and
    # held KL 1.48-1.51 to epoch 120, so 140 epochs leave every threshold time to freeze and
    # hold.  InfoGAN (GAN5) after 60 epochs: lr 5e-4 put its samples nearer the data (median
    # nearest-demonstration distance 0.36 vs 0.43 for 2e-4 after 100 epochs; precision and
    # recall above 0); 150 epochs.  The report plots every model's training curves.
    'study': {
        FAMILY_VAE: TrainConfig(epochs=140, lr=1e-3, beta_growth=1.1, checkpoint_every=10),
        FAMILY_INFOGAN: TrainConfig(epochs=150, lr=5e-4, adam_betas=(0.5, 0.999),
                                    checkpoint_every=10),
    },
    # Study v2 (issue 23): the study's training, and InfoGAN samples smoothed by a centred
    # 21-step moving average after generation, as the authors' evaluation smoothed theirs
    # (docs/infogan_diagnosis.md: on the human-planner data the study's GAN5 has precision 0
    # raw, 0.144 smoothed by 20 steps at epoch 20).  Training is the same as 'study'.
    'study_v2': {
        FAMILY_VAE: TrainConfig(epochs=140, lr=1e-3, beta_growth=1.1, checkpoint_every=10),
        FAMILY_INFOGAN: TrainConfig(epochs=150, lr=5e-4, adam_betas=(0.5, 0.999),
                                    checkpoint_every=10, sample_smoothing=21),
    },
    # Quick InfoGANs: 200 epochs of 8 batches on 2000 demonstrations; with lr 2e-4 (the
    # paper's) GAN5's precision and recall stay 0, with 5e-4 0 / 0.008, with 1e-3 0.02 / 0.05.
    'quick': {
        FAMILY_VAE: TrainConfig(epochs=150, lr=1e-3, beta_growth=1.1, checkpoint_every=10),
        FAMILY_INFOGAN: TrainConfig(epochs=200, lr=1e-3, adam_betas=(0.5, 0.999),
                                    checkpoint_every=10),
    },
}


def profile_config(profile: str, family: str) -> TrainConfig:
    """The TrainConfig of ``family`` under ``profile`` (a key of PROFILES)."""
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; expected one of {tuple(PROFILES)}')
    if family not in FAMILIES:
        raise ValueError(f'unknown family {family!r}; expected one of {FAMILIES}')
    return PROFILES[profile][family]
