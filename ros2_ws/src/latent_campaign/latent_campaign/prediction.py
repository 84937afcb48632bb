"""Prediction of policy performance before training (the paper's point, Sections 1 and 6.3).

A finished study gives, per generative model, the five measures (DiP, DiR, L3, precision,
recall) and the label (the maximum of the seed-averaged EM learning curve).  A ridge regression
on the robust-scaled measures (median removed, divided by the 25-75 interquartile range, as the
paper's ARD inputs) maps measures to the label; :func:`leave_one_out` says how well that works
for a model the fit has not seen, and :func:`predict` scores a new model from its measures
alone -- no policy is trained.

    predict_policy --study runs/study --model path/to/models/NEW     # measures, then label
    predict_policy --study runs/study --metrics NEW.json              # measures already known

Pure numpy / scipy except the CLI's in-process evaluation (evaluator, simulator cores).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
from typing import Any, Mapping, Sequence

import numpy as np

FEATURES = ('dip', 'dir', 'l3_mse', 'precision', 'recall')
RIDGE_ALPHA = 1.0  # on robust-scaled features; small next to the 17 training rows


def _matrix(rows: Sequence[Mapping[str, Any]], features: Sequence[str]) -> np.ndarray:
    return np.asarray([[float(r[f]) for f in features] for r in rows], dtype=np.float64)


class RidgePredictor:
    """label ~ w . robust_scale(measures) + b, with an L2 penalty ``alpha`` on w."""

    def __init__(self, features: Sequence[str] = FEATURES, alpha: float = RIDGE_ALPHA):
        self.features, self.alpha = tuple(features), float(alpha)

    def fit(self, rows: Sequence[Mapping[str, Any]], label: str = 'label') -> RidgePredictor:
        x = _matrix(rows, self.features)
        y = np.asarray([float(r[label]) for r in rows], dtype=np.float64)
        if x.shape[0] < 3:
            raise ValueError(f'need at least 3 models to fit, got {x.shape[0]}')
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError('measures or labels contain NaN or inf')
        self.median = np.median(x, axis=0)
        iqr = np.percentile(x, 75, axis=0) - np.percentile(x, 25, axis=0)
        self.scale = np.where(iqr > 0, iqr, 1.0)  # a constant measure scales by 1 (sklearn)
        z = (x - self.median) / self.scale
        zc, self.y_mean = z - z.mean(axis=0), float(y.mean())
        self.z_mean = z.mean(axis=0)
        a = zc.T @ zc + self.alpha * np.eye(z.shape[1])
        self.coef = np.linalg.solve(a, zc.T @ (y - self.y_mean))
        return self

    def predict(self, rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
        z = (_matrix(rows, self.features) - self.median) / self.scale
        return self.y_mean + (z - self.z_mean) @ self.coef


def spearman(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
             ) -> tuple[float, float]:
    """(rho, two-sided p) of scipy.stats.spearmanr; (nan, nan) for fewer than 3 or constant."""
    from scipy import stats
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan, math.nan
    res = stats.spearmanr(x, y)
    return float(res.statistic), float(res.pvalue)


def leave_one_out(rows: Sequence[Mapping[str, Any]], label: str = 'label',
                  features: Sequence[str] = FEATURES) -> dict[str, Any]:
    """Fit on all models but one, predict the one left out, for every model.

    Returns the per-model predictions, mean absolute and root-mean-square error, the same for
    the trivial predictor (the mean label of the others) for scale, and the Spearman rank
    correlation between the out-of-sample predictions and the actual labels."""
    rows = [r for r in rows if all(math.isfinite(float(r[f])) for f in features)
            and math.isfinite(float(r[label]))]
    if len(rows) < 4:
        raise ValueError(f'leave-one-out needs at least 4 models, got {len(rows)}')
    actual = np.asarray([float(r[label]) for r in rows])
    pred, trivial = np.empty_like(actual), np.empty_like(actual)
    for i in range(len(rows)):
        rest = rows[:i] + rows[i + 1:]
        pred[i] = RidgePredictor(features).fit(rest, label).predict([rows[i]])[0]
        trivial[i] = np.mean([float(r[label]) for r in rest])
    rho, p = spearman(pred, actual)
    return {
        'features': list(features), 'model': f'ridge (alpha {RIDGE_ALPHA}) on robust-scaled '
                                              'measures',
        'n_models': len(rows),
        'per_model': [{'model_id': r['model_id'], 'actual': float(a), 'predicted': float(q)}
                      for r, a, q in zip(rows, actual, pred)],
        'mae': float(np.mean(np.abs(pred - actual))),
        'rmse': float(np.sqrt(np.mean((pred - actual) ** 2))),
        'trivial_mae': float(np.mean(np.abs(trivial - actual))),
        'spearman_rho': rho, 'spearman_p': p,
    }


def predict(study_rows: Sequence[Mapping[str, Any]], measures: Mapping[str, float],
            label: str = 'label') -> dict[str, Any]:
    """The label predicted for a model with ``measures``, fitted on all the study's models,
    with the study's leave-one-out error as its uncertainty."""
    usable = [r for r in study_rows if all(math.isfinite(float(r[f])) for f in FEATURES)
              and math.isfinite(float(r[label]))]
    fit = RidgePredictor().fit(usable, label)
    value = float(fit.predict([measures])[0])
    loo = leave_one_out(usable, label)
    return {'predicted_label': value, 'loo_rmse': loo['rmse'], 'loo_mae': loo['mae'],
            'loo_spearman_rho': loo['spearman_rho'], 'n_models': len(usable),
            'measures': {f: float(measures[f]) for f in FEATURES}}


# --- CLI -------------------------------------------------------------------------------------
def evaluate_in_process(model_dir: Path, dataset: Path, settings_dict: Mapping[str, Any],
                        ) -> dict[str, float]:
    """The model's five measures with the evaluator and simulator cores, with the study's
    evaluation settings (the same numbers the evaluator node would compute)."""
    from evaluator.pipeline import evaluate_model
    from evaluator.settings import EvaluationSettings
    from generative_models.registry import load_model
    from latent_policy_common.dataset import load_dataset
    from yumi_sim_bridge.simulator import YumiSim
    model = load_model(model_dir)
    ds = load_dataset(dataset)
    settings = EvaluationSettings.from_dict(dict(settings_dict))
    with YumiSim() as sim:
        sim.reset(0)
        res = evaluate_model(generate=model.generate, execute=lambda t: sim.execute(t).end_states,
                             prior=model.prior, latent_dim=model.latent_dim,
                             training_end_states=ds.end_states,
                             training_trajectories=ds.trajectories, settings=settings)
    return {f: float(getattr(res, f)) for f in FEATURES}


def main(argv=None) -> int:
    from latent_policy_common.files import read_json, write_json
    ap = argparse.ArgumentParser(description='Predict the policy performance (label) of a '
                                             'generative model from its measures, before any '
                                             'policy training, with a finished study.')
    ap.add_argument('--study', required=True, help='finished campaign folder (metrics/analysis'
                                                   '.json, dataset/)')
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument('--model', help='model folder to evaluate (spec.json, weights.pt)')
    src.add_argument('--metrics', help="an evaluator result JSON of the model (the evaluator "
                                       "node's metrics/<id>.json)")
    ap.add_argument('--exclude', nargs='*', default=(),
                    help='study models left out of the fit (e.g. the model being scored)')
    ap.add_argument('--output', help='write the prediction as JSON here')
    args = ap.parse_args(argv)
    study = Path(args.study)
    try:
        analysis = read_json(study / 'metrics' / 'analysis.json')
        rows = [r for r in analysis['models'] if r['model_id'] not in set(args.exclude)]
        if args.metrics:
            measures = read_json(args.metrics)['measures']
        else:
            some = next(iter(sorted((study / 'metrics').glob('[!a]*.json'))), None)
            if some is None:
                raise FileNotFoundError(f'{study}/metrics has no evaluation to take the '
                                        'settings from')
            print(f'[predict_policy] evaluating {args.model} with the settings of {some.name} '
                  '(the paper settings take about a minute on 2 cores)', flush=True)
            measures = evaluate_in_process(Path(args.model), study / 'dataset',
                                           read_json(some)['settings'])
        out = predict(rows, measures)
    except (FileNotFoundError, KeyError, ValueError) as e:
        print(f'predict_policy: {e}', file=sys.stderr)
        return 2
    m = out['measures']
    print('[predict_policy] measures: ' + ', '.join(f'{k} {v:.4g}' for k, v in m.items()))
    print(f"[predict_policy] predicted label (max seed-averaged EM reward) "
          f"{out['predicted_label']:.3f} +- {out['loo_rmse']:.3f} (leave-one-out RMSE over "
          f"{out['n_models']} study models; rank correlation {out['loo_spearman_rho']:.2f})")
    if args.output:
        write_json(Path(args.output), out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
