"""The campaign's stages, in order: the one list the campaign, its manifest and the report share.

Each stage is resumable: a finished stage is never redone, and a finished item inside a stage
(a model, an evaluation, a policy run) is skipped when the stage is re-run.
"""
from __future__ import annotations

STAGES: tuple[str, ...] = (
    'dataset',      # demonstration data set (build_demonstrations, the simulator core)
    'models',       # the profile's generative models (train_generative_model, --jobs at a time)
    'evaluation',   # every model scored by the evaluator node (DiP/DiR, L3, precision/recall)
    'policies',     # EM policy training for every model x seed through em_trainer nodes
    'baseline',     # the trajectory-space baseline (same optimiser, no generative model)
    'faithful_em',  # EM as eqs. (5)/(6) are written, for the profile's faithful_em.seeds
    'analysis',     # Pearson R, ARD, findings, prediction before training
    'report',       # markdown + CSV + PNG in report/, offline replay of every bag
)
