"""Trial statistics of a deployment (ROS-free): Wilson score intervals and the summary.

Wilson (1927) score interval for a proportion p_hat of n trials at confidence 1 - a
(z = Phi^-1(1 - a/2), 1.96 for 95%):

    centre = (p_hat + z^2 / 2n) / (1 + z^2 / n)
    half   = z / (1 + z^2 / n) * sqrt(p_hat (1 - p_hat) / n + z^2 / 4n^2)

For the success rate this is the textbook interval.  For the mean reward (rewards in [0, 1]) the
same formula is applied with p_hat = the mean reward: a variable in [0, 1] with mean mu has
variance <= mu (1 - mu), the Bernoulli variance the formula assumes, so the interval is
conservative (at least as wide as a normal interval with the true variance would need).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

Z95 = 1.959963984540054  # Phi^-1(0.975)


def wilson_interval(p_hat: float, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a proportion p_hat in [0, 1] over n trials."""
    if n <= 0:
        return float('nan'), float('nan')
    if not 0.0 <= p_hat <= 1.0:
        raise ValueError(f'p_hat must be in [0, 1]; got {p_hat}')
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p_hat + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p_hat * (1.0 - p_hat) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize_trials(trials: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success rate and mean reward with Wilson 95% intervals over the completed trials.

    A trial is a dict with ``status`` (0 = completed), ``reward`` and ``success``; lost trials
    (another status: timeout, dead peer, ...) are counted and listed, not scored.
    """
    done = [t for t in trials if t['status'] == 0]
    lost = [t for t in trials if t['status'] != 0]
    n = len(done)
    rate = sum(bool(t['success']) for t in done) / n if n else float('nan')
    mean = sum(float(t['reward']) for t in done) / n if n else float('nan')
    return {
        'trials': len(trials), 'completed': n, 'lost': len(lost),
        'lost_trials': [{'index': t['index'], 'seed': t['seed'], 'status': t['status_name'],
                         'message': t['message']} for t in lost],
        'success_rate': rate,
        'success_rate_wilson95': list(wilson_interval(rate, n)) if n else [None, None],
        'mean_reward': mean,
        'mean_reward_wilson95': list(wilson_interval(mean, n)) if n else [None, None],
    }
