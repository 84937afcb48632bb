"""The structure of a demonstration data set: how thin its manifold, how reachable its goals.

* **3-NN radii**: each trajectory's (flattened, 553 values) distance to its 3rd nearest
  neighbour in the set (itself excluded): the radii of the k = 3 manifold estimate of the
  precision/recall metric (evaluator.precision_recall.manifold_radii, Kynkaenniemi et al. 2019).
  Quantiles, beside the quantiles of the trajectories' norms: radii far below the norms mean that
  a generated trajectory must match a demonstration to within that distance to count as real.
* **Principal components** for 95% (and 99%) of the variance about the mean.
* **Reachability**: the fraction of the goals whose demonstration the planner accepts on the
  first try (v1: the IK converges and the executed demonstration passes every check; 'human':
  the first draw passes every check, reward.reward's success included), and the distribution
  of the terminal reward of the stored demonstrations.

CLI: ``build_demonstrations --structure [--planner v1|human] [--size 2000] [--seed 0]``.
"""
from __future__ import annotations

import numpy as np

from latent_policy_common import contracts
from latent_policy_common.dataset import Dataset
from yumi_sim_bridge import human_planner as hp
from yumi_sim_bridge import reward
from yumi_sim_bridge.demonstrations import make_planner

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def knn_radii(samples: np.ndarray, k: int = 3, block: int = 512) -> np.ndarray:
    """(N,) float64 distance of each row to its k-th nearest other row (flattened samples)."""
    x = np.asarray(samples, dtype=np.float64).reshape(len(samples), -1)
    n = x.shape[0]
    if n <= k:
        raise ValueError(f'need more than k={k} samples, got {n}')
    sq = np.einsum('ij,ij->i', x, x)
    out = np.empty(n)
    for lo in range(0, n, block):
        hi = min(lo + block, n)
        d2 = sq[lo:hi, None] + sq[None, :] - 2.0 * (x[lo:hi] @ x.T)
        d2[np.arange(hi - lo), np.arange(lo, hi)] = np.inf  # itself excluded
        # the k nearest, their distances recomputed directly (the expansion above loses digits
        # for close rows)
        idx = np.argpartition(d2, k - 1, axis=1)[:, :k]
        exact = np.linalg.norm(x[lo:hi, None, :] - x[idx], axis=2)
        out[lo:hi] = np.sort(exact, axis=1)[:, k - 1]
    return out


def principal_components(samples: np.ndarray, fraction: float) -> int:
    """Number of principal components that explain ``fraction`` of the variance."""
    x = np.asarray(samples, dtype=np.float64).reshape(len(samples), -1)
    s = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    var = np.cumsum(s ** 2) / np.sum(s ** 2)
    return int(np.searchsorted(var, fraction) + 1)


def first_try_acceptance(goals: np.ndarray, planner: str, seed: int = 0) -> np.ndarray:
    """(N,) bool: the planner accepts each goal's demonstration on its first try."""
    pl = make_planner(planner)
    goals = reward.check_task_states(goals)
    ok = np.empty(goals.shape[0], dtype=bool)
    for lo in range(0, goals.shape[0], pl.config.chunk):
        sl = slice(lo, min(lo + pl.config.chunk, goals.shape[0]))
        if planner == 'v1':
            ok[sl] = pl.plan_checked(goals[sl])[3]
        else:
            idx = np.arange(sl.start, sl.stop)
            dr = hp.draw(pl.config, seed, idx, np.zeros(len(idx), np.int64))  # type: ignore
            ok[sl] = pl.plan_draws(goals[sl], dr).ok  # type: ignore[attr-defined]
    return ok


def _quantiles(v: np.ndarray) -> dict[str, float]:
    return {f'q{round(100 * q):02d}': float(np.quantile(v, q)) for q in QUANTILES}


def structure(ds: Dataset, planner: str | None = None, k: int = 3,
              reachability: bool = True) -> dict:
    """The structure report of a data set (module docstring) as a JSON-able dict."""
    traj = contracts.check_trajectories(ds.trajectories)
    planner = planner or ds.metadata.get('planner_name', 'v1')
    radii = knn_radii(traj, k)
    norms = np.linalg.norm(traj.reshape(len(traj), -1).astype(np.float64), axis=1)
    r, success = reward.reward(ds.end_states, ds.goals)
    out: dict = {
        'planner': planner, 'size': len(ds), 'k': k,
        'knn_radius': _quantiles(radii), 'trajectory_norm': _quantiles(norms),
        'median_radius_over_median_norm': float(np.median(radii) / np.median(norms)),
        'components_95': principal_components(traj, 0.95),
        'components_99': principal_components(traj, 0.99),
        'active_steps': _quantiles(ds.active_steps.astype(np.float64)),
        'reward': _quantiles(r), 'success_fraction': float(np.mean(success)),
    }
    if reachability:
        seed = int(ds.metadata.get('seed', 0))
        out['first_try_acceptance'] = float(np.mean(
            first_try_acceptance(ds.goals, planner, seed)))
    return out


def format_structure(rep: dict) -> str:
    """The report as a few lines of text."""
    def q(d: dict, fmt: str = '.3f') -> str:
        return ' '.join(f'{key} {val:{fmt}}' for key, val in d.items())
    lines = [
        f"data set structure: planner {rep['planner']}, {rep['size']} demonstrations",
        f"  {rep['k']}-NN radius       {q(rep['knn_radius'])}",
        f"  trajectory norm   {q(rep['trajectory_norm'])}",
        f"  median radius / median norm {rep['median_radius_over_median_norm']:.4f}",
        f"  principal components: {rep['components_95']} for 95% of the variance, "
        f"{rep['components_99']} for 99%",
        f"  active steps      {q(rep['active_steps'], '.0f')}",
        f"  reward            {q(rep['reward'], '.4f')}; success {rep['success_fraction']:.4f}",
    ]
    if 'first_try_acceptance' in rep:
        lines.append(f"  goals accepted on the first try: {rep['first_try_acceptance']:.4f}")
    return '\n'.join(lines)
