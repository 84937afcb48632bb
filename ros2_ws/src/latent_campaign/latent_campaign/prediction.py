"""Prediction of policy performance before training (the paper's point, Sections 1 and 6.3).

A finished study gives, per generative model, the five measures (DiP, DiR, L3, precision,
recall) and the label (the maximum of the seed-averaged EM learning curve).  The predictor's
design is registered in advance (docs/prediction_registration.md; fixed before any v2 label
existed):

- features: the five measures; L3, precision and recall as log10(x + c) (c = half the smallest
  positive training value: they span orders of magnitude or pile up at 0), then every feature
  median-centred and divided by its interquartile range (std, then 1, where that is 0), all
  fitted on the training rows only;
- a ridge regression with one unpenalised intercept per family (VAE, GAN): the measures
  explain the label within a family; a family the training rows lack takes the pooled one;
- the ridge alpha chosen from ALPHAS by an inner leave-one-out (lowest mean absolute error,
  ties to the larger alpha) inside each outer leave-one-out fold (nested: the held-out model
  never chooses its own alpha);
- :func:`leave_one_out` reports MAE, RMSE and Spearman's rho of the out-of-sample predictions,
  beside the mean-label and family-mean predictors, with permutation p-values (PERMUTATIONS
  permutations of the labels within each family, numpy default_rng(PERMUTATION_SEED), the
  whole nested procedure rerun on each: p = (1 + #{permuted MAE <= MAE}) / (1 + count), and
  likewise rho >=), and the noise ceiling: the labels' seed-to-seed standard error.

:func:`predict` scores a new model from its measures alone -- no policy is trained.

    predict_policy --study results/study --model path/to/models/NEW   # measures, then label
    predict_policy --study results/study --metrics NEW.json           # measures already known

Pure numpy / scipy except the CLI's in-process evaluation (evaluator, simulator cores).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
import tempfile
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.stats import rankdata

from evaluator.correlation import log_offset
from evaluator.correlation import spearman as _spearman
from evaluator.pipeline import evaluate_model
from evaluator.settings import EvaluationSettings
from latent_campaign.profiles import profile_from_manifest
from latent_policy_common.dataset import load_dataset, save_dataset
from latent_policy_common.files import read_json, write_json

FEATURES = ('dip', 'dir', 'l3_mse', 'precision', 'recall')
LOG_FEATURES = ('l3_mse', 'precision', 'recall')  # = evaluator.correlation.LOG_MEASURES
ALPHAS = (100.0, 10.0, 1.0, 0.1, 0.01)  # ridge penalties on the scaled features, largest first
RIDGE_ALPHA = 1.0  # the penalty where too few rows leave no inner leave-one-out to choose it
PERMUTATIONS = 1000
PERMUTATION_SEED = 0
DESIGN = ('ridge with a per-family intercept on the five measures (log10 of L3, precision, '
          'recall), robust-scaled on the training rows; alpha from '
          f'{sorted(ALPHAS)} by inner leave-one-out MAE (nested)')


def _matrix(rows: Sequence[Mapping[str, Any]], features: Sequence[str]) -> np.ndarray:
    return np.asarray([[float(r[f]) for f in features] for r in rows], dtype=np.float64)


def _families(rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
    return np.asarray([str(r.get('family', '')) for r in rows])


class Transform:
    """Log10 of the skewed measures, then median / IQR scaling, fitted on training rows."""

    def __init__(self, features: Sequence[str]):
        self.features = tuple(features)
        self.log = np.asarray([f in LOG_FEATURES for f in self.features])

    def fit(self, x: np.ndarray) -> Transform:
        self.offset = np.asarray([log_offset(x[:, j]) if self.log[j] else 0.0
                                  for j in range(x.shape[1])])
        # The floor of x + c: half the smallest positive training value (= c where a training
        # value is 0); a new model's value below it (a 0 where training had none) is clipped.
        pos = [x[:, j][x[:, j] > 0] for j in range(x.shape[1])]
        self.floor = np.asarray([p.min() / 2 if p.size else 1.0 for p in pos])
        t = self._log(x)
        self.median = np.median(t, axis=0)
        iqr = np.percentile(t, 75, axis=0) - np.percentile(t, 25, axis=0)
        std = t.std(axis=0)
        self.scale = np.where(iqr > 0, iqr, np.where(std > 0, std, 1.0))
        return self

    def _log(self, x: np.ndarray) -> np.ndarray:
        t = np.array(x, dtype=np.float64)
        t[:, self.log] = np.log10(np.maximum(t[:, self.log] + self.offset[self.log],
                                             self.floor[self.log]))
        return t

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return (self._log(x) - self.median) / self.scale


def _operator(x: np.ndarray, fam: np.ndarray, x_new: np.ndarray, fam_new: np.ndarray,
              alpha: float, features: Sequence[str]) -> np.ndarray:
    """H with predictions = H @ y_train: ridge with per-family intercepts fitted on
    (x, fam), predicting (x_new, fam_new).  Linear in the labels, so a permutation test reuses
    it."""
    transform = Transform(features).fit(x)
    z, zn = transform(x), transform(x_new)
    n = len(fam)
    same = (fam[:, None] == fam[None, :]).astype(np.float64)
    g = same / same.sum(axis=1, keepdims=True)  # row i: mean over i's family
    c = np.eye(n) - g
    zc = c @ z
    w = np.linalg.solve(zc.T @ zc + alpha * np.eye(z.shape[1]), zc.T @ c)  # (d, n)
    h = np.empty((len(fam_new), n))
    for k, f in enumerate(fam_new):
        members = fam == f
        e = members / members.sum() if members.any() else np.full(n, 1.0 / n)
        h[k] = e + (zn[k] - e @ z) @ w
    return h


def _nested_operators(x: np.ndarray, fam: np.ndarray, features: Sequence[str]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """For each held-out i and alpha a: outer[i, a] (n,) with prediction_i = outer[i, a] @ y,
    and inner[i, a] (n - 1, n) with the inner leave-one-out residuals = inner[i, a] @ y."""
    n, na = len(fam), len(ALPHAS)
    outer = np.zeros((n, na, n))
    inner = np.zeros((n, na, n - 1, n))
    for i in range(n):
        rest = np.delete(np.arange(n), i)
        for a, alpha in enumerate(ALPHAS):
            outer[i, a, rest] = _operator(x[rest], fam[rest], x[i:i + 1], fam[i:i + 1],
                                          alpha, features)[0]
            for k, j in enumerate(rest):
                rest2 = rest[rest != j]
                inner[i, a, k, rest2] = _operator(x[rest2], fam[rest2], x[j:j + 1],
                                                  fam[j:j + 1], alpha, features)[0]
                inner[i, a, k, j] -= 1.0
    return outer, inner


def _nested_predictions(outer: np.ndarray, inner: np.ndarray, y: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(predictions (P, n), chosen alpha index (P, n)) for label vectors y (P, n)."""
    inner_mae = np.abs(np.einsum('iakn,pn->piak', inner, y)).mean(axis=3)  # (P, n, A)
    choice = np.argmin(inner_mae, axis=2)  # first minimum = the largest alpha of a tie
    pred_all = np.einsum('ian,pn->pia', outer, y)  # (P, n, A)
    pred = np.take_along_axis(pred_all, choice[..., None], axis=2)[..., 0]
    return pred, choice


def choose_alpha(rows: Sequence[Mapping[str, Any]], label: str = 'label',
                 features: Sequence[str] = FEATURES) -> float:
    """The alpha of ALPHAS with the lowest leave-one-out MAE on ``rows`` (ties: larger)."""
    x, fam = _matrix(rows, features), _families(rows)
    y = np.asarray([float(r[label]) for r in rows])
    if len(rows) < 3:
        return RIDGE_ALPHA
    maes = []
    for alpha in ALPHAS:
        res = [(_operator(np.delete(x, j, 0), np.delete(fam, j), x[j:j + 1], fam[j:j + 1],
                          alpha, features)[0] @ np.delete(y, j)) - y[j] for j in range(len(y))]
        maes.append(float(np.mean(np.abs(res))))
    return ALPHAS[int(np.argmin(maes))]


class RidgePredictor:
    """label ~ b_family + w . transform(measures), an L2 penalty ``alpha`` on w (None: chosen
    by leave-one-out on the fitted rows, :func:`choose_alpha`)."""

    def __init__(self, features: Sequence[str] = FEATURES, alpha: float | None = None):
        self.features = tuple(features)
        self.alpha = None if alpha is None else float(alpha)

    def fit(self, rows: Sequence[Mapping[str, Any]], label: str = 'label') -> RidgePredictor:
        x = _matrix(rows, self.features)
        y = np.asarray([float(r[label]) for r in rows], dtype=np.float64)
        if x.shape[0] < 3:
            raise ValueError(f'need at least 3 models to fit, got {x.shape[0]}')
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError('measures or labels contain NaN or inf')
        if self.alpha is None:
            self.alpha = choose_alpha(rows, label, self.features)
        self.x, self.fam, self.y = x, _families(rows), y
        return self

    def predict(self, rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
        h = _operator(self.x, self.fam, _matrix(rows, self.features), _families(rows),
                      float(self.alpha), self.features)  # type: ignore[arg-type]
        return h @ self.y


def spearman(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
             ) -> tuple[float, float]:
    """(rho, two-sided p) of scipy.stats.spearmanr; (nan, nan) for fewer than 3 or constant."""
    return _spearman(a, b)


def _rank_rho(pred: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """Spearman's rho of each row of pred (P, n) with the same row of actual (P, n) (average
    ranks for ties; NaN for a constant row)."""
    rp, ra = rankdata(pred, axis=1), rankdata(actual, axis=1)
    rp -= rp.mean(axis=1, keepdims=True)
    ra -= ra.mean(axis=1, keepdims=True)
    den = np.sqrt((rp ** 2).sum(axis=1) * (ra ** 2).sum(axis=1))
    return np.where(den > 0, (rp * ra).sum(axis=1) / np.where(den > 0, den, 1.0), np.nan)


def _within_family_permutations(fam: np.ndarray, y: np.ndarray, count: int, seed: int
                                ) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = np.tile(y, (count, 1))
    for f in np.unique(fam):
        idx = np.flatnonzero(fam == f)
        out[:, idx] = rng.permuted(out[:, idx], axis=1)
    return out


def noise_ceiling(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The labels' seed-to-seed standard error: per model std(per-seed maxima, ddof 1) /
    sqrt(seeds) (a proxy: the label is the maximum of the seed-averaged curve), its root mean
    square over the models with >= 2 seeds, and sqrt(2 / pi) times that: the MAE a predictor
    that knew every model's many-seed label would still show against these labels (normal
    seed noise)."""
    se = [float(np.std(r['label_per_seed'], ddof=1) / math.sqrt(len(r['label_per_seed'])))
          for r in rows if len(r.get('label_per_seed') or ()) >= 2]
    if not se:
        return {'models': 0, 'label_se_rms': math.nan, 'mae_floor': math.nan}
    rms = float(np.sqrt(np.mean(np.square(se))))
    return {'models': len(se), 'label_se_rms': rms, 'mae_floor': rms * math.sqrt(2 / math.pi)}


def leave_one_out(rows: Sequence[Mapping[str, Any]], label: str = 'label',
                  features: Sequence[str] = FEATURES, permutations: int = PERMUTATIONS,
                  seed: int = PERMUTATION_SEED) -> dict[str, Any]:
    """Fit on all models but one (alpha chosen inside that fold), predict the one left out, for
    every model; the registered design (module docstring).

    Returns the per-model predictions and alphas, MAE, RMSE, the mean-label and family-mean
    predictors' MAE, Spearman's rho of predictions vs labels, the permutation p-values of MAE
    and rho, and the noise ceiling."""
    rows = [r for r in rows if all(math.isfinite(float(r[f])) for f in features)
            and math.isfinite(float(r[label]))]
    if len(rows) < 4:
        raise ValueError(f'leave-one-out needs at least 4 models, got {len(rows)}')
    x, fam = _matrix(rows, features), _families(rows)
    actual = np.asarray([float(r[label]) for r in rows])
    outer, inner = _nested_operators(x, fam, features)
    pred, choice = (v[0] for v in _nested_predictions(outer, inner, actual[None]))
    n = len(rows)
    trivial = np.asarray([np.delete(actual, i).mean() for i in range(n)])
    fam_mean = np.asarray([actual[(fam == fam[i]) & (np.arange(n) != i)].mean()
                           if ((fam == fam[i]).sum() > 1) else trivial[i] for i in range(n)])
    rho, p = spearman(pred, actual)
    mae = float(np.mean(np.abs(pred - actual)))
    perm: dict[str, Any] = {'count': permutations, 'seed': seed, 'within': 'family'}
    if permutations > 0:
        ys = _within_family_permutations(fam, actual, permutations, seed)
        ppred, _ = _nested_predictions(outer, inner, ys)
        pmae = np.abs(ppred - ys).mean(axis=1)
        prho = _rank_rho(ppred, ys)
        perm['mae_p'] = float((1 + np.sum(pmae <= mae)) / (1 + permutations))
        perm['spearman_p'] = (float((1 + np.sum(np.nan_to_num(prho, nan=-2.0) >= rho)) /
                                    (1 + permutations)) if math.isfinite(rho) else math.nan)
    return {
        'features': list(features), 'model': DESIGN,
        'n_models': n,
        'per_model': [{'model_id': r['model_id'], 'family': str(f), 'actual': float(a),
                       'predicted': float(q), 'alpha': ALPHAS[int(c)]}
                      for r, f, a, q, c in zip(rows, fam, actual, pred, choice)],
        'mae': mae,
        'rmse': float(np.sqrt(np.mean((pred - actual) ** 2))),
        'trivial_mae': float(np.mean(np.abs(trivial - actual))),
        'family_mean_mae': float(np.mean(np.abs(fam_mean - actual))),
        'spearman_rho': rho, 'spearman_p': p,
        'permutation': perm,
        'noise_ceiling': noise_ceiling(rows),
    }


def predict(study_rows: Sequence[Mapping[str, Any]], measures: Mapping[str, float],
            label: str = 'label', family: str | None = None,
            permutations: int = PERMUTATIONS) -> dict[str, Any]:
    """The label predicted for a model with ``measures`` (of ``family``: its intercept; None:
    the pooled one), fitted on all the study's models (alpha by leave-one-out on them), with
    the study's nested leave-one-out error as its uncertainty."""
    usable = [r for r in study_rows if all(math.isfinite(float(r[f])) for f in FEATURES)
              and math.isfinite(float(r[label]))]
    fit = RidgePredictor().fit(usable, label)
    value = float(fit.predict([{**measures, 'family': family or ''}])[0])
    loo = leave_one_out(usable, label, permutations=permutations)
    return {'predicted_label': value, 'family': family, 'alpha': fit.alpha,
            'loo_rmse': loo['rmse'], 'loo_mae': loo['mae'],
            'loo_spearman_rho': loo['spearman_rho'],
            'loo_permutation': loo['permutation'], 'noise_ceiling': loo['noise_ceiling'],
            'n_models': len(usable), 'design': DESIGN,
            'measures': {f: float(measures[f]) for f in FEATURES}}


# --- CLI -------------------------------------------------------------------------------------
def evaluate_in_process(model_dir: Path, dataset: Path, settings_dict: Mapping[str, Any],
                        ) -> dict[str, float]:
    """The model's five measures with the evaluator and simulator cores, with the study's
    evaluation settings (the same numbers the evaluator node would compute)."""
    # deferred: torch (the registry) and pybullet (the simulator) are for --model only; the
    # report imports this module for its predictor (the registry ~5 s of import, the
    # simulator ~1 s, python -c after importing this module, under a load of ~10 on 2 cores)
    from generative_models.registry import load_model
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


FAMILY_OF_PRIOR = {'normal': 'vae', 'uniform': 'infogan'}


def settings_from_profile(config: Mapping[str, Any]) -> dict[str, Any]:
    """EvaluationSettings fields from a manifest's profile config (the nested form or the older
    flat one: latent_campaign.profiles.profile_from_manifest)."""
    return profile_from_manifest(config).evaluation.to_dict()


def regenerate_dataset(config: Mapping[str, Any], dest: Path) -> Path:
    """The study's demonstrations rebuilt from its committed seed, size and planner
    (yumi_sim_bridge.demonstrations.build_dataset; one seed gives one data set)."""
    # deferred: the planner's numba kernels (~1 s of import, measured as above) are for
    # --model only
    from yumi_sim_bridge.demonstrations import build_dataset
    p = profile_from_manifest(config)
    return save_dataset(dest, build_dataset(size=p.dataset.size, seed=p.seed,
                                            planner=p.dataset.planner))


def study_analysis_path(study: Path) -> Path:
    """analysis.json of a study: metrics/analysis.json of a campaign folder, or analysis.json
    at the top of a committed results folder (results/study)."""
    for p in (study / 'metrics' / 'analysis.json', study / 'analysis.json'):
        if p.is_file():
            return p
    raise FileNotFoundError(f'{study} has neither metrics/analysis.json (a campaign folder) nor '
                            'analysis.json (a committed results folder)')


def _study_settings(study: Path) -> tuple[dict[str, Any], str]:
    """The study's evaluation settings and where they came from."""
    some = next(iter(sorted((study / 'metrics').glob('[!a]*.json'))), None) \
        if (study / 'metrics').is_dir() else None
    if some is not None:
        return read_json(some)['settings'], f'the settings of {some.name}'
    manifest = study / 'manifest.json'
    if manifest.is_file():
        return settings_from_profile(read_json(manifest)['config']), \
            "the settings of the study's profile (manifest.json)"
    raise FileNotFoundError(f'{study} has neither metrics/<model>.json nor manifest.json to '
                            'take the evaluation settings from')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description='Predict the policy performance (label) of a '
                                             'generative model from its measures, before any '
                                             'policy training, with a finished study.')
    ap.add_argument('--study', required=True,
                    help='finished campaign folder (metrics/analysis.json) or committed results '
                         'folder (analysis.json and manifest.json at its top, e.g. '
                         'results/study)')
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument('--model', help='model folder to evaluate (spec.json, weights.pt)')
    src.add_argument('--metrics', help="an evaluator result JSON of the model (the evaluator "
                                       "node's metrics/<id>.json)")
    ap.add_argument('--family', choices=sorted(FAMILY_OF_PRIOR.values()),
                    help="the model's family (its intercept); default: the model's spec.json, "
                         "or the metrics' prior")
    ap.add_argument('--dataset', help='with --model: the demonstrations to score it against '
                                      "(default: the study's dataset/ if present, else rebuilt "
                                      "from the study's seed and planner)")
    ap.add_argument('--exclude', nargs='*', default=(),
                    help='study models left out of the fit (e.g. the model being scored)')
    ap.add_argument('--permutations', type=int, default=PERMUTATIONS,
                    help='permutations of the leave-one-out test (0: none)')
    ap.add_argument('--output', help='write the prediction as JSON here')
    args = ap.parse_args(argv)
    study = Path(args.study)
    reference = None
    try:
        analysis = read_json(study_analysis_path(study))
        rows = [r for r in analysis['models'] if r['model_id'] not in set(args.exclude)]
        family = args.family
        if args.metrics:
            result = read_json(args.metrics)
            measures = result['measures']
            family = family or FAMILY_OF_PRIOR.get(
                str((result.get('metadata') or {}).get('prior', '')))
        else:
            family = family or read_json(Path(args.model) / 'spec.json').get('family')
            settings, whence = _study_settings(study)
            with tempfile.TemporaryDirectory() as tmp:
                if args.dataset:
                    dataset, reference = Path(args.dataset), f'your data set {args.dataset}'
                elif (study / 'dataset' / 'metadata.json').is_file():
                    dataset, reference = study / 'dataset', f"the study's data set {study}/dataset"
                else:
                    config = read_json(study / 'manifest.json')['config']
                    study_profile = profile_from_manifest(config)
                    size, seed = study_profile.dataset.size, study_profile.seed
                    print(f"[predict_policy] rebuilding the study's {size} demonstrations "
                          f"from seed {seed} (the study's planner)", flush=True)
                    dataset = regenerate_dataset(config, Path(tmp) / 'dataset')
                    reference = (f"{size} demonstrations rebuilt from the study's seed {seed} "
                                 "and planner")
                print(f'[predict_policy] evaluating {args.model} against {reference} with '
                      f'{whence} (the paper settings take about a minute on 2 cores)',
                      flush=True)
                measures = evaluate_in_process(Path(args.model), dataset, settings)
        if family not in FAMILY_OF_PRIOR.values():
            raise ValueError("the model's family is unknown: pass --family vae or infogan")
        out = predict(rows, measures, family=family, permutations=args.permutations)
        out['reference_trajectories'] = reference
    except (FileNotFoundError, KeyError, ValueError) as e:
        print(f'predict_policy: {e}', file=sys.stderr)
        return 2
    m = out['measures']
    if reference:
        print(f'[predict_policy] reference trajectories: {reference}')
    print('[predict_policy] measures: ' + ', '.join(f'{k} {v:.4g}' for k, v in m.items()))
    perm = out['loo_permutation']
    print(f"[predict_policy] predicted label (max seed-averaged EM reward) "
          f"{out['predicted_label']:.3f} +- {out['loo_rmse']:.3f} (leave-one-out RMSE over "
          f"{out['n_models']} study models; rank correlation {out['loo_spearman_rho']:.2f}"
          + (f", permutation p {perm['spearman_p']:.3g}" if 'spearman_p' in perm else '') +
          f'; {family} intercept)')
    if args.output:
        write_json(Path(args.output), out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
