"""Campaign profiles as nested configs loaded from YAML: the shipped profiles resolve to the
values they had as flat dataclasses, files and ``--set`` overrides are validated strictly, the
resolved configuration round-trips through YAML, and the manifest keeps it and refuses a resume
with another one."""
from __future__ import annotations

from dataclasses import fields
import json
from pathlib import Path
import subprocess

import pytest
import yaml

from evaluator.settings import EvaluationSettings
from latent_campaign import campaign
from latent_campaign.manifest import CONFIG_FILE, Manifest
from latent_campaign.profiles import (
    PROFILES,
    STUDY,
    TINY,
    ConfigError,
    Profile,
    load_profile,
    parse_override,
    profile_from_manifest,
    updated,
)
from latent_policy_commander.processes import executable_path

ROOT = Path(__file__).resolve().parents[2]
ALL18 = [f'{f}{i}' for f in ('VAE', 'GAN') for i in range(1, 10)]
DIAGONAL = ['VAE1', 'VAE5', 'VAE9', 'GAN1', 'GAN5', 'GAN9']

# Every leaf of the four profiles as the flat Profile dataclass gave them before profiles
# nested the cores' configs and moved to YAML (main 0a091fd), written out by hand, under their
# new keys.  evaluation.* leaves the old Profile did not have are EvaluationSettings defaults;
# policies.label_budgets, baseline.kinds and faithful_em.configs (added after) are their
# defaults, which keep v1's runs (the white baseline, faithful EM 'paper' only).
PAPER_EVAL = {'mmd_gamma': 15.0, 'interventions': 5, 'samples_per_intervention': 200,
              'resamples': 10, 'permutations': 100, 'significance': 0.001, 'l3_anchors': 50,
              'l3_points': 500, 'l3_train': 350, 'l3_epsilon': 0.2, 'pr_samples': 15000,
              'pr_k': 3}
BEFORE = {
    'paper': {'seed': 0, 'dataset': {'size': 15750, 'planner': 'v1'},
              'models': {'ids': ALL18, 'vae_epochs': 10000, 'gan_epochs': 1000,
                         'train_config': 'paper'},
              'evaluation': PAPER_EVAL,
              'em': {'iterations': 50, 'batch_size': 64, 'reward_target': 0.3},
              'policies': {'seeds': [0, 1, 2], 'label_budgets': [600, 1200]},
              'baseline': {'enabled': True, 'iterations': 0, 'seeds': [],
                           'kinds': ['white']},
              'faithful_em': {'seeds': [], 'configs': ['paper']},
              'simulator': {'execution_mode': 'kinematic'}},
    'study': {'seed': 0, 'dataset': {'size': 15750, 'planner': 'v1'},
              'models': {'ids': ALL18, 'vae_epochs': 140, 'gan_epochs': 150,
                         'train_config': 'study'},
              'evaluation': PAPER_EVAL,
              'em': {'iterations': 25, 'batch_size': 48, 'reward_target': 0.3},
              'policies': {'seeds': [0, 1, 2], 'label_budgets': [600, 1200]},
              'baseline': {'enabled': True, 'iterations': 250, 'seeds': [0, 1],
                           'kinds': ['white']},
              'faithful_em': {'seeds': [0], 'configs': ['paper']},
              'simulator': {'execution_mode': 'kinematic'}},
    'quick': {'seed': 0, 'dataset': {'size': 2000, 'planner': 'v1'},
              'models': {'ids': DIAGONAL, 'vae_epochs': 150, 'gan_epochs': 200,
                         'train_config': 'quick'},
              'evaluation': {**PAPER_EVAL, 'samples_per_intervention': 100, 'resamples': 2,
                             'l3_anchors': 20, 'l3_points': 200, 'l3_train': 140,
                             'pr_samples': 2000},
              'em': {'iterations': 25, 'batch_size': 48, 'reward_target': 0.3},
              'policies': {'seeds': [0], 'label_budgets': [600, 1200]},
              'baseline': {'enabled': True, 'iterations': 0, 'seeds': [],
                           'kinds': ['white']},
              'faithful_em': {'seeds': [], 'configs': ['paper']},
              'simulator': {'execution_mode': 'kinematic'}},
    'tiny': {'seed': 0, 'dataset': {'size': 400, 'planner': 'v1'},
             'models': {'ids': DIAGONAL, 'vae_epochs': 10, 'gan_epochs': 5,
                        'train_config': 'quick'},
             'evaluation': {**PAPER_EVAL, 'samples_per_intervention': 30, 'resamples': 1,
                            'permutations': 50, 'l3_anchors': 5, 'l3_points': 60, 'l3_train': 40,
                            'pr_samples': 300},
             'em': {'iterations': 3, 'batch_size': 16, 'reward_target': 0.3},
             'policies': {'seeds': [0], 'label_budgets': [600, 1200]},
             'baseline': {'enabled': True, 'iterations': 0, 'seeds': [],
                          'kinds': ['white']},
             'faithful_em': {'seeds': [0], 'configs': ['paper']},
             'simulator': {'execution_mode': 'kinematic'}},
}


@pytest.mark.parametrize('name', sorted(BEFORE))
def test_shipped_profiles_resolve_to_the_values_they_had(name):
    got = PROFILES[name].to_dict()
    want = BEFORE[name]
    assert got['name'] == name
    assert set(got) - {'name'} == set(want)
    defaults = EvaluationSettings().to_dict()
    for section, leaves in want.items():
        if not isinstance(leaves, dict):
            assert got[section] == leaves, section
            continue
        if section == 'evaluation':  # the rest: the evaluator's defaults
            leaves = {**{k: v for k, v in defaults.items() if k != 'seed'}, **leaves}
        assert got[section] == leaves, section
    assert PROFILES[name].evaluation.seed == want['seed']


def test_em_section_defaults_are_em_configs():
    from em_trainer.em import EMConfig
    em = Profile(name='x').em
    assert (em.iterations, em.batch_size) == (EMConfig.iterations, EMConfig.batch_size)


def test_a_flat_manifest_config_reads_as_its_profile():
    """results/study's committed manifest.json holds the older flat config."""
    config = json.loads((ROOT / 'results' / 'study' / 'manifest.json').read_text())['config']
    assert 'dataset_size' in config and 'extra' in config
    assert profile_from_manifest(config) == STUDY


@pytest.mark.parametrize('name', sorted(BEFORE))
def test_yaml_round_trip(name, tmp_path):
    p = PROFILES[name]
    assert Profile.from_dict(yaml.safe_load(p.to_yaml())) == p
    f = tmp_path / 'resolved.yaml'
    f.write_text(p.to_yaml())
    assert load_profile(config=f) == p


def test_overrides_are_yaml_values_on_dotted_keys():
    assert parse_override('em.iterations=50') == (['em', 'iterations'], 50)
    assert parse_override('policies.seeds=[0, 1]') == (['policies', 'seeds'], [0, 1])
    assert parse_override('baseline.enabled=false') == (['baseline', 'enabled'], False)
    assert parse_override('evaluation.intervention_range=null')[1] is None
    assert parse_override('dataset.planner=human')[1] == 'human'
    p = load_profile(name='tiny', overrides=[
        'em.iterations=50', 'em.iterations=7', 'evaluation.significance=1e-3',
        'evaluation.l3_epsilon=0.25', 'policies.seeds=[0, 1]', 'em={batch_size: 20}',
        'evaluation.intervention_range=1.25', 'seed=4'])
    assert p.em.iterations == 7  # in order: the last wins
    assert p.em.batch_size == 20 and p.em.reward_target == 0.3  # a mapping merges
    assert p.evaluation.significance == 1e-3  # YAML 1.1 reads 1e-3 as a string
    assert isinstance(p.evaluation.significance, float)
    assert p.evaluation.l3_epsilon == 0.25 and p.evaluation.intervention_range == 1.25
    assert p.policies.seeds == (0, 1) and p.seed == 4 and p.evaluation.seed == 4
    # unchanged elsewhere
    assert p.dataset == TINY.dataset and p.models == TINY.models


@pytest.mark.parametrize('override, message', [
    ('em.iteration=5', "unknown key 'em.iteration'.*valid keys of em: iterations, batch_size, "
                       "reward_target"),
    ('emm.iterations=5', "unknown key 'emm.iterations'.*valid keys: name, seed, dataset"),
    ('em.iterations.x=1', 'em.iterations is a value, not a section'),
    ('em.iterations', 'expected KEY=VALUE'),
    ('evaluation.seed=3', 'evaluation.seed cannot be set: it is the top-level seed'),
])
def test_an_unknown_key_is_named_with_the_valid_ones(override, message):
    with pytest.raises(ConfigError, match=message):
        load_profile(name='tiny', overrides=[override])


@pytest.mark.parametrize('override, message', [
    ('em.iterations=abc', "em.iterations: expected an integer, got 'abc'"),
    ('em.iterations=2.5', 'em.iterations: expected an integer, got 2.5'),
    ('em.iterations=true', 'em.iterations: expected an integer, got True'),
    ('baseline.enabled=1', 'baseline.enabled: expected true/false, got 1'),
    ('policies.seeds=3', 'policies.seeds: expected a list of an integer, got 3'),
    ("policies.seeds=[0, 'x']", r'policies.seeds\[1\]: expected an integer'),
    ('dataset=3', 'dataset: expected a mapping of size, planner'),
    ('evaluation.intervention_range=abc', 'evaluation.intervention_range: expected a number'),
    ('em.batch_size=1', 'em: batch_size must be >= 2'),
    ('evaluation.l3_train=900', 'l3_train must satisfy'),  # the core's own validation
    ('evaluation.dip_top=2', "evaluation.dip_top: the campaign's EvaluateModel goal does not "
                             'carry it'),
    ('models.ids=[VAE1, NOPE]', "unknown grid id 'NOPE'"),
    ('models.train_config=nope', "unknown train_config 'nope'"),
])
def test_a_wrong_value_is_named(override, message):
    with pytest.raises(ConfigError, match=message):
        load_profile(name='tiny', overrides=[override])


def test_files_with_a_base_unknown_keys_and_loops(tmp_path):
    mine = tmp_path / 'mine.yaml'
    mine.write_text('base: tiny\nem:\n  iterations: 4\n')
    p = load_profile(config=mine)
    assert p.name == 'mine' and p == updated(TINY, {'em.iterations': 4, 'name': 'mine'})
    (tmp_path / 'child.yaml').write_text('base: mine.yaml\nname: child\nseed: 2\n')
    child = load_profile(config=tmp_path / 'child.yaml')
    assert child.name == 'child' and child.seed == 2 and child.em.iterations == 4
    (tmp_path / 'bad.yaml').write_text('base: tiny\nevaluation:\n  gama: 3\n')
    with pytest.raises(ConfigError, match=r"bad.yaml: unknown key 'evaluation.gama'; valid "
                                          r'keys of evaluation: measures, components, mmd_gamma'):
        load_profile(config=tmp_path / 'bad.yaml')
    (tmp_path / 'a.yaml').write_text('base: b.yaml\n')
    (tmp_path / 'b.yaml').write_text('base: a.yaml\n')
    with pytest.raises(ConfigError, match='base chain loops'):
        load_profile(config=tmp_path / 'a.yaml')
    (tmp_path / 'nobase.yaml').write_text('base: nosuch\n')
    with pytest.raises(ConfigError, match="no shipped profile 'nosuch'"):
        load_profile(config=tmp_path / 'nobase.yaml')
    (tmp_path / 'list.yaml').write_text('- 1\n')
    with pytest.raises(ConfigError, match='expected a mapping at the top'):
        load_profile(config=tmp_path / 'list.yaml')
    with pytest.raises(ConfigError, match='no profile'):
        load_profile(name='nosuch')


def test_the_cli_prints_the_resolved_config_and_exits_2_on_a_bad_one(tmp_path, capsys):
    mine = tmp_path / 'mine.yaml'
    mine.write_text('base: quick\nname: mine\n')
    assert campaign.main(['--config', str(mine), '--set', 'em.iterations=9',
                          '--print-config']) == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    assert Profile.from_dict(printed) == updated(PROFILES['quick'], {'name': 'mine',
                                                                    'em.iterations': 9})
    assert campaign.main(['--profile', 'tiny', '--set', 'em.iteration=9',
                          '--print-config']) == 2
    err = capsys.readouterr().err
    assert "unknown key 'em.iteration'" in err and 'valid keys of em: iterations' in err
    assert campaign.main(['--profile', 'tiny', '--set', 'em.iterations=x',
                          '--print-config']) == 2
    assert 'em.iterations: expected an integer' in capsys.readouterr().err


def test_the_manifest_keeps_the_resolved_config_and_refuses_another(tmp_path):
    p = updated(TINY, {'em.iterations': 5})
    m = Manifest.open(tmp_path, p, ['dataset'])
    stored = json.loads((tmp_path / 'manifest.json').read_text())
    assert stored['config'] == p.to_dict() and stored['config']['em']['iterations'] == 5
    assert load_profile(config=tmp_path / CONFIG_FILE) == p  # config.yaml reproduces it
    created = m.data['created']
    assert Manifest.open(tmp_path, p, ['dataset']).data['created'] == created  # resumes
    with pytest.raises(ValueError, match=r'another configuration \(profile .tiny.; stored -> '
                                         r'now: em\.iterations: 5 -> 3\).*--fresh.*--config'):
        Manifest.open(tmp_path, TINY, ['dataset'])
    with pytest.raises(ValueError, match=r'evaluation\.pr_samples: 300 -> 301'):
        Manifest.open(tmp_path, updated(p, {'evaluation.pr_samples': 301}), ['dataset'])
    # the CLI says so and exits 2, before any job starts
    run = subprocess.run([str(executable_path('latent_campaign', 'campaign')), '--profile',
                          'tiny', '--output', str(tmp_path)], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 2 and 'em.iterations: 5 -> 3' in run.stderr, run.stderr
    assert json.loads((tmp_path / 'manifest.json').read_text())['config'] == p.to_dict()


def test_a_campaign_folder_with_a_flat_config_resumes_and_is_rewritten(tmp_path):
    """A folder started before the profile nested its sections: its flat config (tiny as the
    old dataclass wrote it) is the same configuration as today's tiny."""
    flat = {'name': 'tiny', 'seed': 0, 'dataset_size': 400, 'planner': 'v1',
            'models': DIAGONAL, 'vae_epochs': 10, 'gan_epochs': 5, 'batch_size': 256,
            'train_config': 'quick', 'gamma': 15.0, 'num_interventions': 5,
            'samples_per_intervention': 30, 'resamples': 1, 'permutations': 50, 'eta': 0.001,
            'l3_anchors': 5, 'l3_points': 60, 'l3_train': 40, 'l3_epsilon': 0.2,
            'pr_samples': 300, 'pr_k': 3, 'policy_seeds': [0], 'em_iterations': 3,
            'em_batch_size': 16, 'reward_target': 0.3, 'baseline': True,
            'baseline_iterations': 0, 'baseline_seeds': [], 'faithful_seeds': [0],
            'execution_mode': 'kinematic', 'extra': {}}
    (tmp_path / 'manifest.json').write_text(json.dumps(
        {'created': 'then', 'config': flat, 'seed': 0, 'stages': {'dataset': {
            'status': 'done'}}}))
    m = Manifest.open(tmp_path, TINY, ['dataset', 'models'])
    assert m.data['config'] == TINY.to_dict() and m.data['created'] == 'then'
    assert m.status('dataset') == 'done' and m.status('models') == 'pending'
    flat['em_iterations'] = 4
    (tmp_path / 'manifest.json').write_text(json.dumps(
        {'created': 'then', 'config': flat, 'seed': 0, 'stages': {}}))
    with pytest.raises(ValueError, match=r'em\.iterations: 4 -> 3'):
        Manifest.open(tmp_path, TINY, ['dataset'])


def test_every_evaluation_setting_is_a_field_of_the_core():
    """The profile's evaluation section is the evaluator's EvaluationSettings itself."""
    assert type(TINY.evaluation) is EvaluationSettings
    keys = set(TINY.to_dict()['evaluation'])
    assert keys == {f.name for f in fields(EvaluationSettings)} - {'seed'}


def test_predict_policy_reads_the_evaluation_settings_of_either_manifest_form():
    from latent_campaign.prediction import settings_from_profile
    flat = json.loads((ROOT / 'results' / 'study' / 'manifest.json').read_text())['config']
    assert settings_from_profile(TINY.to_dict()) == TINY.evaluation.to_dict()
    assert settings_from_profile(flat) == STUDY.evaluation.to_dict()
    assert EvaluationSettings.from_dict(settings_from_profile(TINY.to_dict())) == TINY.evaluation
