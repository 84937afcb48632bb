"""Campaign profiles: the paper's sizes, the study (the paper's sizes that its findings need,
within 3 hours on 2 CPU cores), a quick one for 2 CPU cores, a tiny one for tests."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping

from evaluator.settings import EvaluationSettings
from generative_models.grid import PAPER_GRID, QUICK_IDS

# The paper's evaluation settings have one home: the evaluator's EvaluationSettings defaults.
_EVAL = EvaluationSettings()


@dataclass(frozen=True)
class Profile:
    """Every size of a campaign (paper Section 6 values in the ``paper`` profile)."""

    name: str
    seed: int = 0
    # 1. demonstrations
    dataset_size: int = 15750
    planner: str = 'v1'
    """yumi_sim_bridge.demonstrations.PLANNERS entry ('v1': the study's minimum-jerk planner;
    'human': human-like variation)."""
    # 2. generative models: grid ids (generative_models.grid) and epochs per family
    models: tuple[str, ...] = tuple(spec.model_id for spec in PAPER_GRID)
    vae_epochs: int = 10000
    gan_epochs: int = 1000
    batch_size: int = 256
    train_config: str = 'paper'
    """generative_models.grid.PROFILES entry giving lr, beta schedule and checkpointing."""
    # 3. evaluation (Appendix B / Section 6.3)
    gamma: float = _EVAL.mmd_gamma
    num_interventions: int = _EVAL.interventions
    samples_per_intervention: int = _EVAL.samples_per_intervention
    resamples: int = _EVAL.resamples
    permutations: int = _EVAL.permutations
    eta: float = _EVAL.significance
    l3_anchors: int = _EVAL.l3_anchors
    l3_points: int = _EVAL.l3_points
    l3_train: int = _EVAL.l3_train
    l3_epsilon: float = _EVAL.l3_epsilon
    pr_samples: int = _EVAL.pr_samples
    pr_k: int = _EVAL.pr_k
    # 4./5. EM policy training (Algorithm 1) and the trajectory-space baseline
    policy_seeds: tuple[int, ...] = (0, 1, 2)
    em_iterations: int = 50
    em_batch_size: int = 64
    reward_target: float = 0.3
    baseline: bool = True
    baseline_iterations: int = 0
    """EM iterations of each baseline run (0: em_iterations, the latent runs' budget)."""
    baseline_seeds: tuple[int, ...] = ()
    """Seeds of the baseline (empty: policy_seeds)."""
    faithful_seeds: tuple[int, ...] = ()
    """Seeds of the faithful-EM comparison (em_config 'paper' on every model; empty: skip)."""
    # ROS graph
    execution_mode: str = 'kinematic'
    extra: dict = field(default_factory=dict)

    def evaluation_settings(self) -> EvaluationSettings:
        """The evaluator's settings of this profile (what every evaluation job scores with)."""
        return EvaluationSettings(**settings_from_profile(asdict(self)))


# The profile's evaluation fields (also manifest.json 'config') -> EvaluationSettings fields.
PROFILE_TO_SETTINGS = (('seed', 'seed'), ('gamma', 'mmd_gamma'),
                       ('num_interventions', 'interventions'),
                       ('samples_per_intervention', 'samples_per_intervention'),
                       ('resamples', 'resamples'), ('permutations', 'permutations'),
                       ('eta', 'significance'), ('l3_anchors', 'l3_anchors'),
                       ('l3_points', 'l3_points'), ('l3_train', 'l3_train'),
                       ('l3_epsilon', 'l3_epsilon'), ('pr_samples', 'pr_samples'),
                       ('pr_k', 'pr_k'))


def settings_from_profile(config: Mapping[str, Any]) -> dict[str, Any]:
    """EvaluationSettings fields from a profile's fields or a manifest's profile config (0
    keeps the default)."""
    return {dst: config[src] for src, dst in PROFILE_TO_SETTINGS
            if src in config and (config[src] != 0 or src == 'seed')}


PAPER = Profile(name='paper')

QUICK = replace(
    PAPER, name='quick', dataset_size=2000,
    models=tuple(QUICK_IDS), train_config='quick',
    vae_epochs=150, gan_epochs=200, samples_per_intervention=100, resamples=2, l3_anchors=20,
    l3_points=200, l3_train=140, pr_samples=2000, policy_seeds=(0,), em_iterations=25,
    em_batch_size=48)

# The study: every size the paper's findings need (18 models, 15750 demonstrations, the
# paper's evaluation settings, 3 policy seeds) within 3 hours on 2 CPU cores.  Deviations from
# the paper, stated in the report: epochs and learning rates (generative_models.grid 'study')
# instead of 10000 / 1000 epochs; 25 EM iterations of 48 episodes per run (the budget the EM
# defaults were tuned at); the baseline runs 10x that budget on 2 seeds; the faithful-EM
# comparison on seed 0.
STUDY = replace(
    PAPER, name='study', train_config='study', vae_epochs=140, gan_epochs=150,
    em_iterations=25, em_batch_size=48, baseline_iterations=250, baseline_seeds=(0, 1),
    faithful_seeds=(0,))

TINY = replace(
    QUICK, name='tiny', dataset_size=400,
    vae_epochs=10, gan_epochs=5, samples_per_intervention=30, resamples=1, permutations=50,
    l3_anchors=5, l3_points=60, l3_train=40, pr_samples=300, em_iterations=3, em_batch_size=16,
    faithful_seeds=(0,))

PROFILES = {p.name: p for p in (PAPER, STUDY, QUICK, TINY)}
