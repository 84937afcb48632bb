"""The ROS-free core of the evaluator, in one import.

Measures of Section 5.2 (DiP/DiR, L3, precision/recall), their correlation with policy
performance (Section 6.3), the orchestration that draws the samples through plain callables
(``evaluate_model``), the recomputation from recorded samples (``recompute_from_samples``) and
the JSON result record.  Nothing here imports rclpy.
"""
from __future__ import annotations

from evaluator.correlation import (
    ard_relevance,
    ard_table,
    correlation_table,
    family_tables,
    pearson,
    robust_scale,
)
from evaluator.disentanglement import DisentanglementResult, disentanglement
from evaluator.linearity import LinearityResult, affine_test_mse, local_linearity, sample_ball
from evaluator.mmd import MMDTestResult, mmd2_unbiased, mmd_permutation_test
from evaluator.pipeline import EvaluationCancelled, evaluate_model, recompute_from_samples
from evaluator.precision_recall import manifold_radii, precision_recall, precision_recall_naive
from evaluator.results import EvaluationResult, load_result, save_result
from evaluator.samples import (
    KIND_INTERVENTION,
    KIND_L3,
    KIND_PR_GENERATED,
    KIND_PR_REFERENCE,
    KIND_TRAINING_RESAMPLE,
    KINDS,
    SampleRecord,
    as_record,
)
from evaluator.settings import (
    DIP_SCORE_MEAN_EXCESS,
    DIP_SCORE_MEAN_MMD,
    MEASURE_DIP_DIR,
    MEASURE_L3,
    MEASURE_PRECISION_RECALL,
    MEASURES,
    EvaluationSettings,
    intervention_values,
)
from latent_policy_common.seeding import rng_for

__all__ = [
    'affine_test_mse', 'ard_relevance', 'ard_table', 'as_record', 'correlation_table',
    'DIP_SCORE_MEAN_EXCESS', 'DIP_SCORE_MEAN_MMD', 'disentanglement', 'DisentanglementResult',
    'evaluate_model', 'EvaluationCancelled', 'EvaluationResult', 'EvaluationSettings',
    'family_tables', 'intervention_values', 'KIND_INTERVENTION', 'KIND_L3',
    'KIND_PR_GENERATED', 'KIND_PR_REFERENCE', 'KIND_TRAINING_RESAMPLE', 'KINDS',
    'LinearityResult', 'load_result', 'local_linearity', 'manifold_radii', 'MEASURE_DIP_DIR',
    'MEASURE_L3', 'MEASURE_PRECISION_RECALL', 'MEASURES', 'mmd2_unbiased',
    'mmd_permutation_test', 'MMDTestResult', 'pearson', 'precision_recall',
    'precision_recall_naive', 'recompute_from_samples', 'rng_for', 'robust_scale',
    'sample_ball', 'save_result', 'SampleRecord',
]
