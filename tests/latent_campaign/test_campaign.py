"""End to end: the tiny profile of the campaign through real node processes, killed mid-stage
and resumed with the numbers of the session's uninterrupted reference campaign (bit for bit: same
machine, same build); its report is filled from the run's own numbers; its bags decode with
rosbags and with the independent mcap reader; replay reproduces the online measures."""
from __future__ import annotations

import csv
import json
from pathlib import Path
import shutil
import signal
import subprocess
import time

import pytest

from latent_campaign.profiles import TINY
from latent_policy_commander.processes import executable_path
from lp_testing import campaign_results

TINY_MODELS = frozenset(TINY.models.ids)  # policies/<model>/<seed>: the policies stage's runs

pytestmark = pytest.mark.slow


def _start(folder: Path, env: dict) -> subprocess.Popen:
    return subprocess.Popen([str(executable_path('latent_campaign', 'campaign')), '--profile',
                             'tiny', '--output', str(folder)], env=env,
                            stdout=open(folder.parent / f'{folder.name}.out', 'ab'),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def _stage_status(folder: Path) -> dict:
    try:
        return {k: v['status'] for k, v in
                json.loads((folder / 'manifest.json').read_text())['stages'].items()}
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


@pytest.mark.timeout(2400)  # the session's reference campaign first, then this one
def test_tiny_campaign_killed_mid_stage_resumes_and_reports(tmp_path, node_env,
                                                            reference_tiny):
    folder = tmp_path / 'camp'
    folder.mkdir()
    # The reference's data set and trained models are on disk already, as a resumed campaign
    # finds its finished items (a model's spec.json marks it done); the models stage's own
    # interruption and resume is the signals test's, its training on a cluster the cluster
    # test's.  This run kills and resumes the stages after it.
    for part in ('dataset', 'models'):
        shutil.copytree(reference_tiny.folder / part, folder / part)
    env = {**node_env, 'LP_CAMPAIGN_DOMAIN_ID': node_env['ROS_DOMAIN_ID']}
    proc = _start(folder, env)
    deadline = time.monotonic() + 300
    # Kill it hard while the policy stage runs: its bag is open, its nodes are up and a run
    # has written its first iteration, with runs still to go.
    def runs_done():  # of the policies stage (the baseline and faithful-EM jobs overlap it)
        return len([p for p in (folder / 'policies').glob('*/*/run.json')
                    if p.parent.parent.name in TINY_MODELS])

    # (Policy jobs start as their model is trained and evaluated, so the models and evaluation
    # stages may still be running, e.g. an evaluation job being retried: the kill waits for
    # every model to be trained and for a run that is mid-way.)
    while not (_stage_status(folder).get('policies') == 'running' and
               _stage_status(folder).get('models') == 'done' and
               [p for p in (folder / 'policies').glob('*/*/log.jsonl')
                if p.parent.parent.name in TINY_MODELS and not (p.parent / 'run.json').exists()]):
        assert proc.poll() is None, (folder.parent / 'camp.out').read_text()[-3000:]
        assert time.monotonic() < deadline, 'campaign never reached the policies stage'
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    status = _stage_status(folder)
    assert [status[s] for s in ('dataset', 'models')] == ['done'] * 2
    assert status['evaluation'] in ('running', 'done')
    assert status['policies'] == 'running'
    assert runs_done() < 6
    finished_models = sorted(p.name for p in (folder / 'models').iterdir())
    time.sleep(2.0)  # its nodes got SIGINT from PR_SET_PDEATHSIG and shut down

    proc = _start(folder, env)
    assert proc.wait(600) == 0, (folder.parent / 'camp.out').read_text()[-4000:]
    status = _stage_status(folder)
    assert set(status.values()) == {'done'}, status
    assert sorted(p.name for p in (folder / 'models').iterdir()) == finished_models
    # Each job's bag is its own (bags/<stage>_<item>_<attempt>): a killed attempt's bag is
    # kept and still opens; the resumed run records a new one.
    bags = {p.name for p in (folder / 'bags').iterdir()}
    assert {'evaluation_VAE5_0', 'policies_GAN9_0_0', 'baseline_baseline_0_0'} <= bags, bags
    assert any(b.endswith('_0_1') for b in bags), bags  # the run the kill stopped
    # Bit for bit the numbers of the uninterrupted reference campaign made in this session.
    assert campaign_results(folder) == reference_tiny.results

    # The report's tables hold this run's numbers.
    report = (folder / 'report' / 'report.md').read_text()
    metrics = json.loads((folder / 'metrics' / 'VAE5.json').read_text())
    assert f"{metrics['measures']['dip']:.4g}" in report
    run = json.loads((folder / 'policies' / 'GAN9' / '0' / 'run.json').read_text())
    assert f"{run['max_average_reward']:.4g}" in report
    for name in ('figure3_learning_curves.png', 'figure4_dip_dir.png',
                 'figure5_precision_recall.png', 'table1_vae.csv', 'table2_infogan.csv',
                 'table5_l3.csv', 'table6_ard.csv', 'timeline.png', 'timeline.csv'):
        assert (folder / 'report' / name).stat().st_size > 0, name
    # The timeline of the resumed run: a bar per job it ran on its 2 workers, phases that add
    # up; the manifest has the projected vs measured time of the stages it ran.
    assert '![timeline](timeline.png)' in report and '(timeline.csv)' in report
    with open(folder / 'report' / 'timeline.csv') as f:
        bars = list(csv.DictReader(f))
    assert {b['stage'] for b in bars} >= {'policies', 'policies_showcase', 'faithful_em'}, bars
    assert {b['worker'] for b in bars} <= {'0', '1'} and {b['status'] for b in bars} == {'done'}
    for b in bars:
        parts = [float(b[k]) for k in ('startup_s', 'compute_s', 'teardown_s')]
        assert min(parts) >= 0 and sum(parts) == pytest.approx(float(b['wall_s']), abs=0.02), b
    assert {b['item'] for b in bars if b['stage'] == 'faithful_em'} <= {
        f'{m}_paper_em/0' for m in TINY_MODELS}
    timing = json.loads((folder / 'manifest.json').read_text())['timing']
    assert {'policies', 'faithful_em', 'report'} <= set(timing['measured_s']), timing
    assert timing['ratio_measured_to_projected']['faithful_em'] > 0, timing

    # Replay reproduces every online measure and learning curve.
    replay = json.loads((folder / 'report' / 'replay.json').read_text())
    assert len(replay['evaluations']) >= 6
    assert all(r['status'] == 'ok' for r in replay['evaluations'])
    # The runs in progress at the kill (one per policy worker) may have lost their last
    # unclosed split ('incomplete'); no recorded iteration may disagree with the online curve,
    # and every other run is complete: 6 models + the baseline + 6 faithful-EM runs.
    statuses = [r['status'] for r in replay['curves']]
    assert 'mismatch' not in statuses, replay['curves']
    assert len(statuses) == 13 and statuses.count('ok') >= 11, statuses
    assert {r['run_id'] for r in replay['curves']} >= {'VAE1_paper_em/0', 'baseline/0'}
    out = subprocess.run([str(executable_path('latent_campaign', 'replay_bags')), str(folder),
                          '--json', str(tmp_path / 'replay.json')], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr

    # Prediction before training: a model left out of the fit is scored from its measures,
    # which predict_policy computes with the evaluator core and the study's settings; they
    # equal the evaluator node's.
    pred = tmp_path / 'pred.json'
    out = subprocess.run([str(executable_path('latent_campaign', 'predict_policy')), '--study',
                          str(folder), '--model', str(folder / 'models' / 'VAE5'), '--exclude',
                          'VAE5', '--output', str(pred)], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    got = json.loads(pred.read_text())
    assert got['n_models'] == 5 and 0.0 <= got['predicted_label'] == got['predicted_label']
    for k, v in got['measures'].items():
        assert v == pytest.approx(metrics['measures'][k], rel=1e-9, abs=1e-12), k

    # The bags decode with an independent reader (mcap + mcap-ros2-support), file by file.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    seen = set()
    for f in sorted((folder / 'bags').glob('*/*.mcap')):
        with open(f, 'rb') as fh:
            for _s, channel, _m, decoded in make_reader(
                    fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                seen.add(channel.topic.rsplit('/', 1)[-1])
                if channel.topic.endswith('/episodes'):
                    assert 0.0 <= decoded.reward <= 1.0
    assert {'episodes', 'evaluation_samples', 'metrics', 'joint_states',
            'image_raw'} <= seen, seen


def test_manifest_of_an_older_profile_resumes(tmp_path):
    """A folder started before Profile's dataset.planner existed resumes (the field compares
    as its default 'v1'); another planner is another configuration, refused naming the key."""
    from latent_campaign.manifest import Manifest
    from latent_campaign.profiles import TINY, updated
    m = Manifest.open(tmp_path, TINY, ['dataset'])
    del m.data['config']['dataset']['planner']  # as written before the field existed
    m.save()
    Manifest.open(tmp_path, TINY, ['dataset'])
    with pytest.raises(ValueError, match=r"another configuration.*dataset\.planner: 'v1' -> "
                                         r"'human'"):
        Manifest.open(tmp_path, updated(TINY, {'dataset.planner': 'human'}), ['dataset'])
