"""The campaign's timeline and time projection cores on synthetic event logs (ROS-free, fast):
a job's phases from its events, the rates they give, and the 2-worker schedule that projects
overlapping stages as the manifest measures them."""
from __future__ import annotations

import json

import pytest

from latent_campaign.profiles import TINY, updated
from latent_campaign.progress import comparison_table
from latent_campaign.schedule import plan_jobs, simulate
from latent_campaign.timeline import (
    job_rows,
    load_records,
    measured_rates,
    plot,
    stage_spans,
    write_csv,
)

A, B = 'tcp://127.0.0.1:1', 'tcp://127.0.0.1:2'


def _records(run='r2', t0=100.0):
    r = [
        {'ev': 'campaign_start', 't': t0, 'profile': 'tiny', 'workers': 2},
        {'ev': 'stage_start', 'stage': 'models', 't': t0 + 1},
        {'ev': 'executor', 't': t0 + 3},
        # a training on worker A: start-up 2 s, 10 s of epochs, 1 s to finish
        {'task': f'models:VAE1:{run}', 'ev': 'job_start', 't': t0 + 4, 'worker': A},
        {'task': f'models:VAE1:{run}', 'ev': 'compute', 't0': t0 + 6, 't1': t0 + 16,
         'worker': A},
        {'task': f'models:VAE1:{run}', 'ev': 'job_end', 't': t0 + 17, 'status': 'done',
         'cpu_s': 12.5, 'worker': A},
        # a policy run on worker B: 0.5 s before its graph, 4.5 s bring-up, 15 s of EM,
        # 3 s tear-down and 0.2 s after
        {'task': f'policies:VAE1/0:{run}', 'ev': 'job_start', 't': t0 + 5, 'worker': B},
        {'task': f'policies:VAE1/0:{run}', 'ev': 'domain', 't': t0 + 5.5, 'job': 'p'},
        {'task': f'policies:VAE1/0:{run}', 'ev': 'graph_up', 't': t0 + 10, 'job': 'p'},
        {'task': f'policies:VAE1/0:{run}', 'ev': 'episodes', 't': t0 + 15, 'iteration': 1},
        {'task': f'policies:VAE1/0:{run}', 'ev': 'episodes', 't': t0 + 20, 'iteration': 2},
        {'task': f'policies:VAE1/0:{run}', 'ev': 'graph_times', 't': t0 + 25, 'job': 'p',
         'open_s': 19.5, 'close_s': 3.0},
        {'task': f'policies:VAE1/0:{run}', 'ev': 'domain_free', 't': t0 + 28, 'job': 'p'},
        {'task': f'policies:VAE1/0:{run}', 'ev': 'job_end', 't': t0 + 28.2, 'status': 'done',
         'worker': B},
        {'ev': 'stage_end', 'stage': 'models', 't': t0 + 18},
    ]
    return [{**x, 'run': run} for x in r]


def test_job_rows_split_each_job_into_its_phases_on_its_worker(tmp_path):
    path = tmp_path / 'jobs.jsonl'
    older = _records('r1', 0.0)[:5]  # an earlier, interrupted run of the same folder
    path.write_text(''.join(json.dumps(x) + '\n' for x in older + _records()) + '{"cut')
    recs = load_records(path)
    assert {r['run'] for r in recs} == {'r2'}
    rows = {r['job']: r for r in job_rows(recs)}
    assert set(rows) == {'models:VAE1', 'policies:VAE1/0'}
    m, p = rows['models:VAE1'], rows['policies:VAE1/0']
    assert (m['worker'], m['kind'], m['status'], m['cpu_s']) == (0, 'model', 'done', 12.5)
    assert [m[k] for k in ('start_s', 'startup_s', 'compute_s', 'teardown_s', 'end_s')] == \
        pytest.approx([4, 2, 10, 1, 17])
    assert (p['worker'], p['kind'], p['iterations']) == (1, 'policy', 2)
    assert [p[k] for k in ('start_s', 'startup_s', 'compute_s', 'teardown_s', 'wall_s')] == \
        pytest.approx([5, 5, 15, 3.2, 23.2])
    assert stage_spans(recs) == {'models': pytest.approx((1.0, 18.0))}

    csv_path = write_csv(list(rows.values()), tmp_path / 'timeline.csv')
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith('job,stage,item,kind,worker,status,start_s')
    assert len(lines) == 3 and 'policies:VAE1/0,policies,VAE1/0,policy,1,done,5.00' in lines[2]
    png = plot(list(rows.values()), stage_spans(recs), tmp_path / 'timeline.png')
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_a_still_running_job_has_no_negative_phase():
    recs = [x for x in _records() if not (x.get('task', '').startswith('policies')
                                           and x['ev'] in ('graph_times', 'domain_free',
                                                           'job_end'))]
    p = next(r for r in job_rows(recs) if r['kind'] == 'policy')
    assert p['status'] == 'running'
    assert p['startup_s'] == pytest.approx(5) and p['compute_s'] == 0 and p['teardown_s'] == 0


def test_measured_rates_from_the_phases():
    prof = updated(TINY, {'em.iterations': 2, 'em.batch_size': 10, 'models.vae_epochs': 5,
                           'dataset.size': 400})
    rates = {k: s / u for k, (s, u) in measured_rates(_records(), prof).items()}
    assert rates['executor_start'] == pytest.approx(3)
    assert rates['graph_up/policy'] == pytest.approx(4.5)
    assert rates['graph_down/policy'] == pytest.approx(3.0)
    assert rates['job_overhead'] == pytest.approx(0.5)  # outside the graph; no dispatch gap
    assert rates['model_start'] == pytest.approx(3)
    assert rates['vae_epoch'] == pytest.approx(10 / (5 * 0.4))  # per epoch per 1000 demos
    assert rates['latent_episode/b10'] == pytest.approx(15 / 20)
    assert 'gan_epoch' not in rates and 'evaluate/tiny' not in rates
    # per core: the training used 12.5 CPU s in 13 s (0.96 of a core), the policy run is not
    # recorded (the jobs' mean, the same 0.96)
    core = {k: s / u for k, (s, u) in measured_rates(_records(), prof, per_core=True).items()}
    assert core['model_start'] == pytest.approx(3 * 12.5 / 13)
    assert core['latent_episode/b10'] == pytest.approx(15 / 20 * 12.5 / 13)


# A two-model profile whose schedule is worked out by hand below.
PROFILE = updated(TINY, {'models.ids': ('VAE1', 'GAN1'), 'policies.seeds': (0,),
                         'faithful_em.seeds': (), 'em.iterations': 2, 'em.batch_size': 10,
                         'models.vae_epochs': 10, 'models.gan_epochs': 10,
                         'dataset.size': 1000})
RATES = {'executor_start': 2, 'job_overhead': 0, 'dataset_demo': 0.01, 'model_start': 0,
         'vae_epoch': 1, 'gan_epoch': 2, 'evaluate/tiny': 3, 'latent_episode/b10': 0.5,
         'baseline_episode/b10': 0.25, 'showcase': 1, 'analysis/tiny': 1, 'report/tiny': 2,
         **{f'graph_{d}/{k}': 1 for d in ('up', 'down')
            for k in ('evaluation', 'policy', 'showcase')}}
STAGES = ['dataset', 'models', 'evaluation', 'policies', 'baseline', 'faithful_em',
          'analysis', 'report']


def test_the_plan_follows_the_campaigns_submission():
    jobs = plan_jobs(PROFILE, STAGES)
    assert [j.key for j in jobs] == [
        'dataset:dataset', 'models:VAE1', 'models:GAN1', 'evaluation:VAE1', 'evaluation:GAN1',
        'policies:VAE1/0', 'policies:GAN1/0', 'baseline:baseline/0',
        'policies_showcase:showcase', 'baseline_showcase:showcase']
    deps = {j.key: j.deps for j in jobs}
    assert deps['policies:GAN1/0'] == ('models:GAN1',)
    assert deps['baseline:baseline/0'] == ('dataset:dataset',)
    # a resumed run: finished items are not submitted, their dependents wait for nothing
    done = {('models', 'VAE1'), ('policies', 'VAE1/0')}
    again = plan_jobs(PROFILE, STAGES[1:], lambda s, i: (s, i) in done)
    assert 'models:VAE1' not in {j.key for j in again}
    assert next(j for j in again if j.key == 'evaluation:VAE1').deps == ()


def test_the_schedule_overlaps_stages_on_two_workers():
    sim = simulate(PROFILE, plan_jobs(PROFILE, STAGES), STAGES, RATES.get, workers=2)
    assert sim is not None
    # Worked by hand: the cluster is up at 2; dataset 2-12 (w0); VAE1 12-22 (w0), GAN1 12-32
    # (w1); eval VAE1 22-27, policy VAE1 27-39 (w0); eval GAN1 32-37, policy GAN1 37-49 (w1,
    # before the baseline: higher priority); baseline 39-46 (w0); the policies showcase when
    # the main loop has the stage's runs, 49-52; the baseline's after it, 52-55; analysis
    # 55-56, report 56-58.  A stage counts from its first job's start (or the previous
    # stage's end) to when the main loop has it.
    spans = {s: (a, b) for s, (a, b) in sim['stages'].items()}
    assert spans == {'dataset': (0, 12), 'models': (12, 32), 'evaluation': (22, 37),
                     'policies': (27, 52), 'baseline': (39, 55), 'faithful_em': (55, 55),
                     'analysis': (55, 56), 'report': (56, 58)}
    assert sim['wall'] == 58
    assert sum(b - a for a, b in spans.values()) == 91  # the sum is not the wall time
    workers = {s.job.key: (s.worker, s.start) for s in sim['jobs']}
    assert workers['baseline:baseline/0'] == (workers['policies:VAE1/0'][0], 39)
    assert workers['policies:GAN1/0'] == (workers['evaluation:GAN1'][0], 37)


def test_one_worker_runs_everything_in_turn_and_a_missing_rate_projects_nothing():
    sim = simulate(PROFILE, plan_jobs(PROFILE, STAGES), STAGES, RATES.get, workers=1)
    assert sim is not None
    busy = sum(sum(s.phases) for s in sim['jobs'])
    assert sim['wall'] == pytest.approx(2 + busy + 3)  # cluster start, jobs, analysis+report
    rates = {k: v for k, v in RATES.items() if k != 'gan_epoch'}
    assert simulate(PROFILE, plan_jobs(PROFILE, STAGES), STAGES, rates.get) is None
    # an unmeasured batch size takes the nearest measured one's rate per episode
    other = updated(PROFILE, {'em.batch_size': 12})
    rates = {k.replace('/b10', '/b16'): v for k, v in RATES.items()}
    sim16 = simulate(other, plan_jobs(other, STAGES), STAGES, rates.get)
    assert sim16 is not None
    pol = next(s for s in sim16['jobs'] if s.job.key == 'policies:VAE1/0')
    assert pol.phases[1] == pytest.approx(0.5 * 2 * 12)


def test_the_comparison_table_gives_measured_over_projected():
    lines, ratios = comparison_table({'models': 100.0, 'policies': 200.0},
                                     {'models': 120.0, 'policies': 150.0, 'analysis': 3.0})
    assert ratios == pytest.approx({'models': 1.2, 'policies': 0.75})
    assert len(lines) == 4 and lines[1].split()[-1] == '1.20' and lines[3].split()[-1] == '-'


def test_a_job_waits_on_the_worker_that_holds_its_dependency():
    # Every training is queued on the data set's worker; the other worker steals GAN1
    # (4 s) and, done with it while VAE1 (10 s) trains, runs GAN1's evaluation (queued with it, as
    # Dask queues a task where its input is) instead of the VAE5 training still queued on the
    # first worker, which waits for it: this is how the models stage stretches in a campaign.
    prof = updated(PROFILE, {'models.ids': ('GAN1', 'VAE1', 'VAE5'), 'models.gan_epochs': 2,
                            'baseline.enabled': False})
    sim = simulate(prof, plan_jobs(prof, STAGES), STAGES, RATES.get, workers=2)
    assert sim is not None
    at = {s.job.key: (s.worker, s.start) for s in sim['jobs']}
    w_ds = at['dataset:dataset'][0]
    other = 1 - w_ds
    assert at['models:GAN1'] == (other, 12) and at['models:VAE1'] == (w_ds, 12)
    assert at['evaluation:GAN1'] == (other, 16)
    assert at['models:VAE5'] == (w_ds, 22)


def test_a_policy_stage_ends_with_its_showcase_while_other_jobs_run():
    prof = updated(PROFILE, {'faithful_em.seeds': (0,)})
    # the VAE1 faithful run (on the other worker) ends while the policies showcase runs
    rates = {**RATES, 'faithful_episode/b10': 0.45}
    sim = simulate(prof, plan_jobs(prof, STAGES), STAGES, rates.get, workers=2)
    assert sim is not None
    ends = {s.job.key: s.end for s in sim['jobs']}
    for stage in ('policies', 'baseline', 'faithful_em'):
        show = ends[f'{stage}_showcase:showcase']
        assert sim['stages'][stage][1] == show, stage
        assert show >= max(v for k, v in ends.items() if k.startswith(f'{stage}:'))
    assert sim['wall'] == sim['stages']['report'][1]
