"""The campaign's time projection: its jobs, what each costs, and their schedule on the workers.

ROS-free.  :func:`plan_jobs` lists the jobs a campaign run submits, in the order and with the
priorities and dependencies of ``Campaign._start_jobs`` (plus each policy stage's showcase,
submitted once the stage's runs are done).  :func:`job_cost` is one job's seconds in three
phases (start-up / graph bring-up, compute, finish / tear-down) plus the per-job overhead, from
rates (seconds per unit of work, latent_campaign.progress.Rates):

=========================== ============================================================
``executor_start``          the embedded cluster's start (once per campaign run)
``job_overhead``            a job's time outside its phases (Dask dispatch, imports)
``dataset_demo``            the data set's CLI per demonstration
``model_start``             a training's start-up and finish (torch, data set, checkpoints)
``vae_epoch`` / ``gan_epoch`` per epoch per 1000 demonstrations
``graph_up/<kind>``         graph bring-up of an evaluation / policy / showcase job
``graph_down/<kind>``       its tear-down
``evaluate/<profile>``      one model's evaluation, its graph aside (the profile's settings)
``evaluation_fixed``,       a profile without its own: fixed + unit x :func:`evaluation_work`
``evaluation_unit``         (fitted over the measured profiles by scripts/calibrate_rates.py)
``<method>_episode/b<B>``   one EM episode at batch size B (rollout + its share of the
                            M-step), method latent / baseline / faithful
``showcase``                a showcase's motion
``analysis/<profile>``, ``report/<profile>``  the client's last two stages
=========================== ============================================================

Each rate is measured with the workers sharing the machine as a campaign runs them (2 workers
on 2 cores for the reference, config/reference_rates.json).  :func:`simulate` schedules the jobs
on the workers as Dask does for them (a job whose dependency is done is queued on the worker
that ran it; a free worker takes its queued job of highest priority, then the earliest
submitted, and with none of its own steals the job that has waited longest in the other
workers' queues; Dask's own stealing is not deterministic, this rule came closest to the
campaigns measured, docs/performance.md) and follows the
campaign's main loop through the stages, which
gives each stage's time the way the manifest measures it (from its first job's start, or from
when the previous stage finished, to when the main loop has all its results) and the
campaign's wall time: the stages overlap, the projection is not their sum.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

from latent_policy_common import graph_contract as gc

STAGE_ORDER = ('dataset', 'models', 'evaluation', 'policies', 'baseline', 'faithful_em',
               'analysis', 'report')
JOB_STAGES = STAGE_ORDER[:6]
POLICY_STAGES = ('policies', 'baseline', 'faithful_em')
STAGE_METHOD = {'baseline': 'baseline', 'faithful_em': 'faithful'}
"""A policy stage's rate key prefix (<method>_episode/b<B>); 'latent' for 'policies'."""

RateGet = Callable[[str], 'float | None']


@dataclass(frozen=True)
class PlannedJob:
    stage: str
    item: str
    kind: str                 # dataset, model, evaluation, policy, showcase
    deps: tuple[str, ...]     # the keys of the jobs it waits for
    priority: int
    model_id: str = ''
    method: str = ''          # latent, baseline, faithful (policy jobs)
    iterations: int = 0

    @property
    def key(self) -> str:
        return f'{self.stage}:{self.item}'


def priority(stage: str) -> int:
    """Campaign.submit's Dask priority: earlier stages first."""
    return len(STAGE_ORDER) - STAGE_ORDER.index(stage)


class PolicyRun(NamedTuple):
    """One policy run of a policy stage: its model ('baseline' for the trajectory-space
    baseline), method, seed and named EM configuration ('' the tuned defaults)."""

    model_id: str
    method: str
    seed: int
    em_config: str = ''

    @property
    def run_name(self) -> str:
        """policies/<run name>/ (graph_contract.run_name, the em_trainer node's run id:
        'VAE1_paper_em', 'baseline_rbf8_em')."""
        return gc.run_name(self.model_id, self.em_config)

    @property
    def item(self) -> str:
        return gc.run_id(self.model_id, self.em_config, self.seed)


def baseline_em_config(kind: str) -> str:
    """The em_config of a trajectory-space baseline kind: '' for 'white' (v1's run name
    'baseline'), the kind itself for 'rbf<K>' (ValueError for an unknown kind)."""
    # deferred: em_trainer imports torch (~3.3 s), which campaign --help, --print-config and
    # the campaign's ROS-free profile tests never need (see progress.this_machine)
    from em_trainer.actions import basis_of_kind
    return kind if basis_of_kind(kind) else ''


def check_policy_configs(profile) -> None:
    """ValueError naming a baseline kind or faithful EM configuration of ``profile`` that the
    em_trainer would refuse (checked when a campaign opens, not when its job runs)."""
    from em_trainer.em import em_config_overrides  # deferred: torch (baseline_em_config)
    for kind in profile.baseline.kinds:
        baseline_em_config(kind)
    for name in profile.faithful_em.configs:
        if 'trajectory_basis' in em_config_overrides(name, profile.em.batch_size):
            raise ValueError(f'faithful_em.configs: {name!r} is a baseline kind, not an EM '
                             'configuration of the latent EM')


def policy_runs(profile) -> list[tuple[str, list[PolicyRun], int]]:
    """(stage, runs, iterations) of the policy stages (the campaign's Campaign.policy_runs and
    the projection's schedule): the latent runs; each baseline kind on the baseline seeds; each
    faithful EM configuration on every model for the faithful seeds."""
    p = profile
    out = [('policies', [PolicyRun(m, 'latent', s) for m in p.models.ids
                                       for s in p.policies.seeds],
            p.em.iterations)]
    if p.baseline.enabled:
        out.append(('baseline', [PolicyRun('baseline', 'trajectory_space', s,
                                           baseline_em_config(kind))
                                 for kind in p.baseline.kinds
                                 for s in p.baseline.seeds or p.policies.seeds],
                    p.baseline.iterations or p.em.iterations))
    if p.faithful_em.seeds:
        out.append(('faithful_em', [PolicyRun(m, 'latent', s, c) for c in p.faithful_em.configs
                                    for m in p.models.ids for s in p.faithful_em.seeds],
                    p.em.iterations))
    return out


def plan_jobs(profile, stages: list[str], item_done: Callable[[str, str], bool] | None = None
              ) -> list[PlannedJob]:
    """The jobs a campaign run submits for ``stages`` (those not done), in submission order;
    ``item_done(stage, item)``: the item's output exists already (not submitted).  A policy
    stage's showcase comes last: it is submitted when the main loop has the stage's runs."""
    def done(stage: str, item: str) -> bool:
        return item_done is not None and item_done(stage, item)

    p, jobs = profile, []
    ds = ('dataset:dataset',) if 'dataset' in stages else ()
    if ds:
        jobs.append(PlannedJob('dataset', 'dataset', 'dataset', (), priority('dataset')))
    models: dict[str, str] = {}
    if 'models' in stages:
        for m in p.models.ids:
            if not done('models', m):
                jobs.append(PlannedJob('models', m, 'model', ds, priority('models'),
                                       model_id=m))
                models[m] = f'models:{m}'
    if 'evaluation' in stages:
        for m in p.models.ids:
            if not done('evaluation', m):
                jobs.append(PlannedJob('evaluation', m, 'evaluation',
                                       (models[m],) if m in models else (),
                                       priority('evaluation'), model_id=m))
    showcases = []
    for stage, runs, iterations in policy_runs(p):
        if stage not in stages:
            continue
        n = len(jobs)
        for r in runs:
            if not done(stage, r.item):
                m = r.model_id
                dep = (models[m],) if m in models else ds if r.method != 'latent' else ()
                jobs.append(PlannedJob(stage, r.item, 'policy', dep, priority(stage),
                                       model_id=m, iterations=iterations,
                                       method=STAGE_METHOD.get(stage, 'latent')))
        if len(jobs) > n:
            showcases.append(PlannedJob(f'{stage}_showcase', 'showcase', 'showcase', (),
                                        priority(stage)))
    return jobs + showcases


def evaluation_work(profile) -> float:
    """A profile's evaluation size in generated samples and the pairwise work on them (a
    proxy, for a profile without a measured ``evaluate/<profile>`` rate)."""
    e = profile.evaluation
    dip = e.interventions * e.samples_per_intervention * max(1, e.resamples)
    return (dip * (1 + e.permutations / 100) + e.l3_anchors * e.l3_points
            + e.pr_samples * (1 + e.pr_samples / 1000))


def lookup(get: RateGet, key: str) -> tuple[float | None, str]:
    """A rate with its fallbacks: a batch-size key from the nearest measured batch size of the
    method, then of latent EM; (value, the key used)."""
    v = get(key)
    if v is not None:
        return v, key
    if '_episode/b' in key:
        method, batch = key.split('_episode/b')
        for m in dict.fromkeys((method, 'latent')):
            near = nearest_batch(get, m, int(batch))
            if near is not None:
                return get(f'{m}_episode/b{near}'), f'{m}_episode/b{near}'
    return None, key


KNOWN_BATCHES = (8, 16, 24, 32, 48, 64, 96, 128)


def nearest_batch(get: RateGet, method: str, batch: int) -> int | None:
    have = [b for b in KNOWN_BATCHES if get(f'{method}_episode/b{b}') is not None]
    return min(have, key=lambda b: abs(b - batch)) if have else None


def job_cost(job: PlannedJob, profile, get: RateGet) -> tuple[float, float, float] | None:
    """(start-up or bring-up, compute, finish or tear-down) seconds of ``job``, the per-job
    overhead in the first; None when a rate it needs is not known."""
    p = profile
    over = get('job_overhead') or 0.0

    def need(key: str) -> float:
        v, _ = lookup(get, key)
        if v is None:
            raise KeyError(key)
        return v

    try:
        if job.kind == 'dataset':
            return over, need('dataset_demo') * p.dataset.size, 0.0
        if job.kind == 'model':
            fam = 'vae' if job.model_id.startswith('VAE') else 'gan'
            epochs = p.models.vae_epochs if fam == 'vae' else p.models.gan_epochs
            return (over + need('model_start'),
                    need(f'{fam}_epoch') * epochs * p.dataset.size / 1000, 0.0)
        kind = 'policy' if job.kind == 'policy' else job.kind
        up, down = need(f'graph_up/{kind}'), need(f'graph_down/{kind}')
        if job.kind == 'evaluation':
            rate = get(f'evaluate/{p.name}')
            compute = rate if rate is not None else (
                need('evaluation_fixed') + need('evaluation_unit') * evaluation_work(p))
        elif job.kind == 'policy':
            compute = need(f'{job.method}_episode/b{p.em.batch_size}') * (
                job.iterations * p.em.batch_size)
        else:
            compute = need('showcase')
        return over + up, compute, down
    except KeyError:
        return None


@dataclass
class Scheduled:
    job: PlannedJob
    worker: int
    start: float
    phases: tuple[float, float, float]

    @property
    def end(self) -> float:
        return self.start + sum(self.phases)


def simulate(profile, jobs: list[PlannedJob], stages: list[str], get: RateGet,
             workers: int = 2) -> dict | None:
    """The projected schedule: {'stages': {stage: (start, end)}, 'jobs': [Scheduled],
    'wall': seconds}, times from the campaign's start; None when a rate is missing."""
    costs = {}
    for j in jobs:
        c = job_cost(j, profile, get)
        if c is None:
            return None
        costs[j.key] = c
    tail = {}
    for s in ('analysis', 'report'):
        if s in stages:
            v = get(f'{s}/{profile.name}') or get(f'{s}/any')
            if v is None:
                return None
            tail[s] = v
    order = {j.key: i for i, j in enumerate(jobs)}
    by_key = {j.key: j for j in jobs}
    queued: dict[str, int | None] = {}  # ready, not started: the worker it is queued on
    ran_on: dict[str, int] = {}
    ready_t: dict[str, float] = {}  # when it was queued
    by_stage: dict[str, list[str]] = {}
    for j in jobs:
        by_stage.setdefault(j.stage, []).append(j.key)
    showcase = {j.stage.split('_showcase')[0]: j for j in jobs if j.kind == 'showcase'}
    submitted = {j.key for j in jobs if j.kind != 'showcase'}
    free_at = [0.0] * max(1, workers)
    running: list[Scheduled] = []
    finished: dict[str, float] = {}
    started: dict[str, Scheduled] = {}
    stage_t: dict[str, list[float]] = {}
    t = 0.0
    job_stages = [s for s in stages if s in JOB_STAGES]
    first_job_stage = next((s for s in stages if s in JOB_STAGES), None)
    main = 0  # index into ``stages`` the main loop waits on
    main_since = 0.0  # when it reached that stage
    if first_job_stage is not None:
        opened = get('executor_start') or 0.0
        free_at = [opened] * len(free_at)

    def first_start(stage: str) -> float | None:
        ts = [started[k].start for k in by_stage.get(stage, []) if k in started]
        return min(ts) if ts else None

    while True:
        # the main loop: finish every stage whose jobs (and showcase) are done
        while main < len(stages):
            s = stages[main]
            if s in tail:
                stage_t[s] = [main_since, main_since + tail[s]]
                main_since += tail[s]
                main += 1
                continue
            keys = by_stage.get(s, [])
            if not all(k in finished for k in keys):
                break
            end = max([main_since] + [finished[k] for k in keys])
            sc = showcase.get(s)
            if sc is not None and s in job_stages:
                if sc.key not in submitted:
                    submitted.add(sc.key)
                    t = max(t, end)
                    break
                if sc.key not in finished:
                    break
                end = max(end, finished[sc.key])
            fs = first_start(s)
            stage_t[s] = [min(main_since, fs) if fs is not None else main_since, end]
            main_since = end
            main += 1
        if main >= len(stages) and not running:
            break
        # jobs whose dependencies are done go to the worker that holds their result (Dask's
        # data locality); jobs without one to any worker
        for j in jobs:
            if j.key in submitted and j.key not in started and j.key not in queued and all(
                    d in finished for d in j.deps):
                queued[j.key] = ran_on[j.deps[-1]] if j.deps else None
                ready_t[j.key] = t
        # a free worker runs its own job of highest priority (then the earliest submitted);
        # with none of its own it steals the one queued longest on a busy worker
        for w in sorted(range(len(free_at)), key=lambda i: (free_at[i], i)):
            if free_at[w] > t + 1e-9 and running:
                continue
            mine = [k for k, q in queued.items() if q in (w, None)]
            pick: str | None
            if mine:
                pick = min(mine, key=lambda k: (-by_key[k].priority, order[k]))
            else:  # steal the job that has waited longest (closest to the campaigns measured)
                pick = min(queued, key=lambda k: (ready_t[k], order[k]), default=None)
            if pick is None:
                break
            del queued[pick]
            sch = Scheduled(by_key[pick], w, max(t, free_at[w]), costs[pick])
            started[pick] = sch
            ran_on[pick] = w
            running.append(sch)
            free_at[w] = sch.end
        if not running:
            if main < len(stages):  # nothing can run: a dependency outside this run
                return None
            break
        nxt = min(running, key=lambda r: r.end)
        running.remove(nxt)
        t = nxt.end
        finished[nxt.job.key] = t
    return {'stages': {s: tuple(v) for s, v in stage_t.items()},
            'jobs': list(started.values()), 'wall': max([main_since] + list(finished.values()))}
