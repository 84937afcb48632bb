"""predict_policy on a committed results folder (analysis.json and manifest.json at its top, no
metrics/ or dataset/): --metrics scores known measures; --model evaluates a model against the
demonstrations rebuilt from the study's seed and planner, or against the user's data set."""
from __future__ import annotations

import json
import math
from pathlib import Path
import shutil

import pytest

from latent_campaign import prediction as P
from latent_campaign.prediction import settings_from_profile

ROOT = Path(__file__).resolve().parents[2]
STUDY = ROOT / 'results' / 'study'
# Small evaluation settings: seconds on one core (the study's take about a minute).
SMALL = {'samples_per_intervention': 40, 'resamples': 2, 'permutations': 10, 'l3_anchors': 4,
         'l3_points': 60, 'l3_train': 40, 'pr_samples': 300, 'pr_k': 3}


def test_metrics_against_the_committed_study(tmp_path, capsys):
    a = json.loads((STUDY / 'analysis.json').read_text())
    gan5 = next(r for r in a['models'] if r['model_id'] == 'GAN5')
    metrics = tmp_path / 'M.json'
    metrics.write_text(json.dumps({'measures': {m: gan5[m] for m in P.FEATURES},
                                   'metadata': {'prior': 'uniform'}}))
    out = tmp_path / 'pred.json'
    rc = P.main(['--study', str(STUDY), '--metrics', str(metrics), '--exclude', 'GAN5',
                 '--permutations', '20', '--output', str(out)])
    assert rc == 0, capsys.readouterr().err
    got = json.loads(out.read_text())
    rows = [r for r in a['models'] if r['model_id'] != 'GAN5']
    want = P.predict(rows, gan5, family='infogan', permutations=0)
    assert got['n_models'] == 17 and got['family'] == 'infogan'  # the prior says InfoGAN
    assert got['predicted_label'] == pytest.approx(want['predicted_label'], abs=1e-12)
    assert 'predicted label' in capsys.readouterr().out
    # Without a family (no prior in the metadata, no --family): a clear error, exit 2.
    metrics.write_text(json.dumps({'measures': {m: gan5[m] for m in P.FEATURES}}))
    assert P.main(['--study', str(STUDY), '--metrics', str(metrics)]) == 2
    assert '--family' in capsys.readouterr().err
    # A folder with no analysis: exit 2 naming both layouts.
    assert P.main(['--study', str(tmp_path), '--metrics', str(metrics), '--family', 'vae']) == 2
    assert 'analysis.json' in capsys.readouterr().err


def _committed_layout(tmp_path: Path, size: int) -> Path:
    """results/study's committed files, its profile shrunk to a small data set and small
    evaluation settings (same seed and planner)."""
    study = tmp_path / 'study'
    study.mkdir()
    shutil.copy(STUDY / 'analysis.json', study / 'analysis.json')
    manifest = json.loads((STUDY / 'manifest.json').read_text())
    manifest['config'].update(SMALL, dataset_size=size)
    (study / 'manifest.json').write_text(json.dumps(manifest))
    return study


def test_model_against_rebuilt_demonstrations_or_the_users(tmp_path, capsys, tiny_models,
                                                           demo_dataset,
                                                           one_torch_thread_module):
    from evaluator.settings import EvaluationSettings
    study = _committed_layout(tmp_path, size=400)  # demo_dataset: build_dataset(400, seed=0)
    out = tmp_path / 'pred.json'
    rc = P.main(['--study', str(study), '--model', str(tiny_models / 'VAE1'),
                 '--permutations', '0', '--output', str(out)])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert 'reference trajectories: 400 demonstrations rebuilt from' in text.out
    got = json.loads(out.read_text())
    assert got['family'] == 'vae' and math.isfinite(got['predicted_label'])
    settings = settings_from_profile(json.loads((study / 'manifest.json').read_text())
                                     ['config'])
    assert EvaluationSettings.from_dict(settings).pr_samples == 300
    want = P.evaluate_in_process(tiny_models / 'VAE1', demo_dataset, settings)
    for k, v in want.items():  # rebuilt from seed 0 and the planner: the same data set
        assert got['measures'][k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    # The user's own data set, said in the output.
    rc = P.main(['--study', str(study), '--model', str(tiny_models / 'VAE1'), '--dataset',
                 str(demo_dataset), '--permutations', '0', '--output', str(out)])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert f'reference trajectories: your data set {demo_dataset}' in text.out
    assert json.loads(out.read_text())['measures'] == got['measures']
