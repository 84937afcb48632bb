"""Generative-model measures (DiP/DiR, L3, precision/recall, Pearson, ARD).

The evaluator node and the offline bag recomputation are thin layers over ``evaluator.metrics``.
"""
