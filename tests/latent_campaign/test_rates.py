"""The machine's rates file (latent_campaign.progress.Rates): a rate measured under load or an
epoch rate from a small data set does not project later campaigns (a loaded helper's campaign
once made the study's projection 7.9 h instead of ~3 h)."""
from __future__ import annotations

import json

import pytest

from latent_campaign import progress
from latent_campaign.progress import Rates


def _rates(tmp_path, load, size=15750):  # noqa: ARG001 (load: the fixture set it)
    r = Rates('cpu', tmp_path / 'rates.json')
    r.dataset_size = size
    return r


@pytest.fixture
def load(monkeypatch):
    """Set the load average per core the measurements see."""
    box = {'v': 1.0}
    monkeypatch.setattr(progress, 'load_per_core', lambda: box['v'])
    return box


def test_rate_at_normal_load_projects_next_campaign(tmp_path, load):
    r = _rates(tmp_path, load)
    r.measure('gan_epoch', 3.0, 15.75)
    r.save()
    entry = json.loads((tmp_path / 'rates.json').read_text())['cpu']['gan_epoch']
    assert entry['load_per_core'] == 1.0 and entry['value'] == pytest.approx(3.0 / 15.75)
    value, source = Rates('cpu', tmp_path / 'rates.json').get('gan_epoch')
    assert value == pytest.approx(3.0 / 15.75) and source.startswith('this machine')


def test_rate_under_load_is_saved_but_not_used_and_never_replaces_a_usable_one(tmp_path, load):
    r = _rates(tmp_path, load)
    r.measure('vae_epoch', 2.0, 10.0)
    r.save()
    load['v'] = 10.0  # ten runnable tasks per core: other engineers' work
    r2 = _rates(tmp_path, load)
    r2.measure('vae_epoch', 80.0, 10.0)
    r2.measure('model_start', 19.0, 1.0)
    r2.save()
    data = json.loads((tmp_path / 'rates.json').read_text())['cpu']
    assert data['vae_epoch']['value'] == pytest.approx(0.2)  # the usable one kept
    assert data['model_start']['load_per_core'] == 10.0
    r3 = Rates('cpu', tmp_path / 'rates.json')
    assert r3.get('vae_epoch')[0] == pytest.approx(0.2)
    value, source = r3.get('model_start')
    assert source.startswith('reference') and value == r3.reference['model_start']
    lines = progress.projection_lines(_profile(), r3, 2)
    assert any('not used: 1 rates' in line for line in lines)


def test_epoch_rates_of_a_small_data_set_are_not_saved(tmp_path, load):
    r = _rates(tmp_path, load, size=400)
    r.measure('gan_epoch', 5.0, 0.4)
    r.measure('graph_up/policy', 6.0, 1.0)
    r.save()
    data = json.loads((tmp_path / 'rates.json').read_text())['cpu']
    assert 'gan_epoch' not in data and 'graph_up/policy' in data
    assert r.get('gan_epoch')[1] == 'measured by this campaign'  # its own ETA still uses it


def test_entries_without_a_recorded_load_are_not_used(tmp_path):
    (tmp_path / 'rates.json').write_text(json.dumps(
        {'cpu': {'gan_epoch': {'value': 0.787, 'measured': '2026-12-20T02:22:14+00:00'}}}))
    r = Rates('cpu', tmp_path / 'rates.json')
    assert r.get('gan_epoch') == (r.reference['gan_epoch'], r.reference_source)


def _profile():
    from latent_campaign.profiles import PROFILES
    return PROFILES['study']
