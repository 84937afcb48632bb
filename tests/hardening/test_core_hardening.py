"""ROS-free pieces of the hardening: model folders confined to models_dir and keyed by
what is on disk, spec validation, request paths, settings bounds, and the cooperative cancel hooks
of the evaluator's long loops (results bit-identical with the hook, abandoned when it raises)."""
from __future__ import annotations

import json
import math
import os
import shutil

import numpy as np
import pytest

from evaluator.disentanglement import disentanglement
from evaluator.precision_recall import precision_recall
from evaluator.settings import EvaluationSettings
from generative_models.registry import (
    CheckpointError,
    ModelPathError,
    confined_model_dir,
    model_fingerprint,
    read_spec,
)


@pytest.fixture
def models(tiny_models, tmp_path):
    return shutil.copytree(tiny_models, tmp_path / 'models')


def test_confined_model_dir(models, tmp_path):
    base = models.resolve()
    assert confined_model_dir('VAE1', models) == base / 'VAE1'
    assert confined_model_dir('./x/../VAE1', models) == base / 'VAE1'
    assert confined_model_dir(str(base / 'GAN1'), models) == base / 'GAN1'
    shutil.copytree(models / 'VAE1', tmp_path / 'out')
    (models / 'LINK').symlink_to(tmp_path / 'out', target_is_directory=True)
    for key in ('../out', str(tmp_path / 'out'), 'LINK', '.', '', '/', 'a\x00b', 'x' * 300,
                '/'.join(['y' * 200] * 25)):
        with pytest.raises(ModelPathError):
            confined_model_dir(key, models)
    with pytest.raises(CheckpointError, match='not found'):
        confined_model_dir('VAE9', models)


def _respec(folder, **kw):
    spec = json.loads((folder / 'spec.json').read_text())
    spec.update(kw)
    (folder / 'spec.json').write_text(json.dumps(spec))


def test_fingerprint_refuses_foreign_ids_and_outside_weights(models):
    spec, sha = model_fingerprint(models / 'VAE1')
    assert sha == spec['weights_sha256']
    shutil.copytree(models / 'GAN1', models / 'FAKE')
    _respec(models / 'FAKE', model_id='VAE1')
    with pytest.raises(CheckpointError, match='folder'):
        model_fingerprint(models / 'FAKE')
    shutil.copytree(models / 'GAN1', models / 'LNK')
    _respec(models / 'LNK', model_id='LNK')
    os.unlink(models / 'LNK' / 'weights.pt')
    os.symlink(models / 'VAE1' / 'weights.pt', models / 'LNK' / 'weights.pt')
    with pytest.raises(CheckpointError, match='outside'):
        model_fingerprint(models / 'LNK')


@pytest.mark.parametrize('field,value', [
    ('latent_dim', 3.5), ('latent_dim', 0), ('latent_dim', -1), ('latent_dim', 'abc'),
    ('latent_dim', 1e9), ('latent_dim', True), ('latent_dim', 10 ** 6),
    ('weights_file', '../VAE1/weights.pt'), ('weights_file', '/etc/passwd'),
    ('weights_file', ''), ('weights_file', 5), ('model_id', ''), ('model_id', 7),
    ('weights_sha256', 'nothex'), ('weights_sha256', None)])
def test_read_spec_refuses_malformed_fields(models, field, value):
    _respec(models / 'GAN1', **{field: value})
    with pytest.raises(CheckpointError, match=field):
        read_spec(models / 'GAN1')


@pytest.mark.parametrize('kw', [
    {'mmd_gamma': math.inf}, {'mmd_gamma': 1e308}, {'mmd_gamma': math.nan},
    {'l3_epsilon': math.inf}, {'l3_epsilon': 1e30}, {'intervention_range': math.inf},
    {'intervention_range': 1e30}, {'significance': math.nan}, {'mmd_gamma': True}])
def test_settings_refuse_non_finite_and_degenerate_values(kw):
    with pytest.raises(ValueError, match='invalid evaluation settings'):
        EvaluationSettings(**kw)


def test_paper_settings_still_valid():
    s = EvaluationSettings()
    assert (s.mmd_gamma, s.l3_epsilon, s.intervention_range) == (15.0, 0.2, None)


@pytest.mark.graph  # node_runtime needs rclpy
def test_confined_path():
    pytest.importorskip('rclpy')
    from latent_policy_common.node_runtime import confined_path
    root = '/tmp/lp_root'
    assert str(confined_path('a/b', root, 'p')).endswith('/lp_root/a/b')
    for bad in ('../x', '/etc', '/', 'a/' + 'n' * 256, 'd/' * 2100, '', 'a\x00'):
        with pytest.raises(ValueError):
            confined_path(bad, root, 'p')
    assert str(confined_path('/etc', None, 'p')) == '/etc'


class Stop(Exception):
    pass


def test_precision_recall_cancel_hook_is_bit_identical_and_stops():
    rng = np.random.default_rng(0)
    real, gen = rng.normal(size=(300, 20)), rng.normal(size=(260, 20))
    calls = []
    plain = precision_recall(real, gen, k=3, row_batch=64, col_batch=100)
    hooked = precision_recall(real, gen, k=3, row_batch=64, col_batch=100,
                              check_cancel=lambda: calls.append(1))
    assert plain == hooked and len(calls) > 10

    def stop_after(n):
        def check():
            calls.append(1)
            if len(calls) > n:
                raise Stop
        return check
    calls.clear()
    with pytest.raises(Stop):
        precision_recall(real, gen, k=3, row_batch=64, col_batch=100, check_cancel=stop_after(3))
    assert len(calls) == 4


def test_disentanglement_cancel_hook_is_bit_identical_and_stops():
    from evaluator.disentanglement import nan_equal
    rng = np.random.default_rng(1)
    s = EvaluationSettings(samples_per_intervention=20, resamples=3, permutations=30,
                           mmd_chunk=6)
    gen = {(li, d): rng.normal(size=(20, 6)) for li in range(2) for d in range(5)}
    tr = {(li, d, r): rng.normal(size=(20, 6)) for li in range(2) for d in range(5)
          for r in range(3)}
    values = list(np.linspace(-1.5, 1.5, 5))
    calls = []
    plain = disentanglement(gen, tr, values, s)
    hooked = disentanglement(gen, tr, values, s, check_cancel=lambda: calls.append(1))
    assert nan_equal(plain.to_dict(), hooked.to_dict()) and len(calls) == 15

    def stop():
        raise Stop
    with pytest.raises(Stop):
        disentanglement(gen, tr, values, s, check_cancel=stop)
