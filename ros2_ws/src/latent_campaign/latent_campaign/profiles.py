"""Campaign profiles: the paper's sizes, a quick one for 2 CPU cores, a tiny one for tests."""
from __future__ import annotations

from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class Profile:
    """Every size of a campaign (paper Section 6 values in the ``paper`` profile)."""

    name: str
    seed: int = 0
    # 1. demonstrations
    dataset_size: int = 15750
    # 2. generative models: grid ids (generative_models.grid) and epochs per family
    models: tuple[str, ...] = tuple(f'VAE{i}' for i in range(1, 10)) + tuple(
        f'GAN{i}' for i in range(1, 10))
    vae_epochs: int = 10000
    gan_epochs: int = 1000
    batch_size: int = 256
    # 3. evaluation (Appendix A / Section 6.3)
    gamma: float = 15.0
    num_interventions: int = 5
    samples_per_intervention: int = 200
    resamples: int = 10
    permutations: int = 100
    eta: float = 0.001
    l3_anchors: int = 50
    l3_points: int = 500
    l3_train: int = 350
    l3_epsilon: float = 0.2
    pr_samples: int = 15000
    pr_k: int = 3
    # 4./5. EM policy training (Algorithm 1) and the trajectory-space baseline
    policy_seeds: tuple[int, ...] = (0, 1, 2)
    em_iterations: int = 50
    em_batch_size: int = 64
    reward_target: float = 0.3
    baseline: bool = True
    # ROS graph
    execution_mode: str = 'kinematic'
    extra: dict = field(default_factory=dict)


PAPER = Profile(name='paper')

QUICK = replace(
    PAPER, name='quick', dataset_size=2000,
    models=('VAE1', 'VAE5', 'VAE9', 'GAN1', 'GAN5', 'GAN9'),
    vae_epochs=150, gan_epochs=60, samples_per_intervention=100, resamples=2, l3_anchors=20,
    l3_points=200, l3_train=140, pr_samples=2000, policy_seeds=(0,), em_iterations=25,
    em_batch_size=48)

TINY = replace(
    QUICK, name='tiny', dataset_size=400, models=('VAE1', 'VAE5', 'VAE9', 'GAN1', 'GAN5', 'GAN9'),
    vae_epochs=10, gan_epochs=5, samples_per_intervention=30, resamples=1, permutations=50,
    l3_anchors=5, l3_points=60, l3_train=40, pr_samples=300, em_iterations=3, em_batch_size=16)

PROFILES = {p.name: p for p in (PAPER, QUICK, TINY)}
