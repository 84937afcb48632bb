"""campaign: the whole study of the paper's Section 6 as a graph of node processes.

Stages (latent_campaign.stages; each resumable: a finished stage is never redone, a finished
item inside a stage is skipped when the stage is re-run):

1. dataset     demonstration data set (``build_demonstrations``, the simulator core)
2. models      the profile's generative models (``train_generative_model``), a job each
3. evaluation  every model scored by an ``evaluator`` node (DiP/DiR, L3, precision/recall), a
               job each with a graph of its own; bag ``bags/evaluation_<model>_<k>``
4. policies    EM policy training for every model x seed through an ``em_trainer`` node, a job
               each (simulator + generator + trainer of its own); bag
               ``bags/policies_<model>_<seed>_<k>`` (episodes, joint states, camera), and the
               stage's best episode as a motion in ``bags/policies_showcase_<k>``
5. baseline    the trajectory-space baseline (``baseline.iterations``), each of the
               profile's ``baseline.kinds``; ``bags/baseline_*``
6. faithful_em EM with eqs. (5)/(6) as written (em_config 'paper') for ``faithful_em.seeds``,
               or each of the profile's ``faithful_em.configs`` (one change at a time)
7. analysis    Pearson R with p-values and ARD per family and combined (Tables 3, 4, 6),
               the findings and the prediction of the label before training
8. report      markdown + CSV + PNG in ``report/``

    campaign --profile quick --output runs/quick        (the README's main job)
    campaign --profile paper --output runs/paper        (the paper's sizes; GPU when present)
    campaign --config my.yaml --set em.iterations=50    (a profile file, a value overridden)

The profile (latent_campaign.profiles) nests the cores' configs; ``--print-config`` shows the
resolved one, which the manifest and ``config.yaml`` of the campaign folder keep.

The campaign folder holds ``manifest.json`` (the resolved config, seeds, versions, stage
status) and ``config.yaml`` (the resolved config); a resume with another config is refused.

Stages 1-6 are Dask jobs (latent_campaign.jobs) submitted at once with their dependencies as
futures: an evaluation or a policy run starts as soon as its model exists.  ``--executor local``
(default) runs them on an embedded LocalCluster on 127.0.0.1 (``--jobs`` worker processes, one
thread each, no dashboard); ``--scheduler tcp://HOST:PORT`` on a running cluster whose workers
see the campaign folder at the same path (checked at start).  A job whose worker dies is run
again (``--retries``) and resumes from its own checkpoint.

Ctrl-C (SIGINT) or SIGTERM once: no new work starts, every running job stops its CLI child and
nodes (SIGINT, SIGKILL after a grace period, by PID; told by a stop file in the campaign
folder), every running stage is marked 'interrupted' with the items that were running, one
line says how to resume, exit code 130.  Twice: everything
started is killed at once.  Progress: a line per running job (epoch / EM iteration, loss /
mean reward) and ETAs from measured rates (latent_campaign.progress).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path
import shlex
import shutil
import sys
import threading
import time
import traceback
from types import SimpleNamespace
import uuid
import zlib

from latent_campaign import jobs, schedule
from latent_campaign.executor import Executor
from latent_campaign.jobs import JobContext
from latent_campaign.manifest import CONFIG_FILE, DONE, RUNNING, Manifest
from latent_campaign.profiles import PROFILES, ConfigError, Profile, load_profile, profile_names
from latent_campaign.progress import (
    Board,
    EpisodeJobs,
    Rates,
    comparison_table,
    describe_machine,
    device_kind,
    projected,
    projection,
    projection_lines,
    this_machine,
)
from latent_campaign.replay import replay_campaign
from latent_campaign.stages import STAGES
from latent_campaign.timeline import load_records, measured_rates
from latent_policy_commander.processes import STOP, Interrupted
from latent_policy_common.dds import discovery_range
from latent_policy_common.files import write_json

log = logging.getLogger('campaign')

TIMELINE_EVENTS = ('job_start', 'job_end', 'compute', 'episodes', 'domain', 'graph_up',
                   'graph_times', 'domain_free')
JOB_STAGES = ('dataset', 'models', 'evaluation', 'policies', 'baseline', 'faithful_em')


class StageError(RuntimeError):
    pass


def method_rate(stage: str) -> str:
    """The rate key prefix of a policy stage's episodes (latent_campaign.schedule)."""
    return schedule.STAGE_METHOD.get(stage, 'latent')


class Campaign:
    def __init__(self, profile: Profile, folder: Path, jobs: int = 2, device: str = 'auto',
                 scheduler: str | None = None, retries: int = 2):
        self.profile, self.folder, self.jobs, self.device = profile, folder, jobs, device
        self.scheduler, self.retries = scheduler, retries
        schedule.check_policy_configs(profile)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.manifest = Manifest.open(folder, profile, list(STAGES))
        self.name = ''.join(c if c.isalnum() else '_' for c in folder.resolve().name)
        self.domain_id = int(os.environ.get('LP_CAMPAIGN_DOMAIN_ID',
                                            1 + zlib.crc32(str(folder.resolve()).encode()) % 100))
        self.logs = folder / 'logs'
        self.logs.mkdir(exist_ok=True)
        self.ex: Executor | None = None  # while jobs run
        self.futures: dict[str, dict] = {}  # stage -> item -> Dask future
        self.run_token = uuid.uuid4().hex[:12]
        self._lock = threading.RLock()  # the manifest and job table: main + event threads
        self._running: dict[str, str] = {}  # job item -> its stage
        self._t0: dict[str, float] = {}  # stage -> when it started (monotonic)
        self._episodes: dict[str, EpisodeJobs] = {}
        self._domains: list[dict] = []  # the jobs' domain ids (logs/domains.jsonl)
        self.board = Board()
        self.rates = Rates(device_kind(device))
        self.rates.dataset_size = profile.dataset.size
        self.resume_command = (  # main() sets the command as it was given
            f'campaign --profile {profile.name} --output {folder}'
            if profile == PROFILES.get(profile.name) else
            f'campaign --config {folder / CONFIG_FILE} --output {folder}')
        self._stage = ''
        self._interrupted_items: list[str] = []

    # --- paths -------------------------------------------------------------------------------
    @property
    def dataset(self) -> Path:
        return self.folder / 'dataset'

    @property
    def models_dir(self) -> Path:
        return self.folder / 'models'

    def metrics_path(self, model_id: str) -> Path:
        return self.folder / 'metrics' / f'{model_id}.json'

    def policy_dir(self, run_name: str, seed: int) -> Path:
        """policies/<run_name>/<seed>/: run_name is the model id, 'baseline', or with a named
        EM configuration '<model id>_<em_config>_em' ('VAE1_paper_em', 'baseline_rbf8_em':
        graph_contract.run_name, the trainer's run id)."""
        return self.folder / 'policies' / run_name / str(seed)

    # --- the executor ------------------------------------------------------------------------
    def context(self) -> JobContext:
        return JobContext(folder=str(self.folder.resolve()), profile=self.profile,
                          device=self.device, name=self.name, domain_base=self.domain_id,
                          run_token=self.run_token, grace=STOP.grace)

    def _open_executor(self) -> None:
        gpu = device_kind(self.device) == 'cuda'
        self.ex = Executor(self.scheduler, self.jobs, gpu=gpu, retries=self.retries)
        self.ex.check_shared_folder(self.folder.resolve(), self.run_token)
        self.ex.subscribe(self.context().topic, self._on_event)
        self.record(ev='executor', t=time.time(), workers=self.jobs)
        self.board.write(f'[campaign] executor: {self.ex.describe()}')
        STOP.on_request.append(self._tell_jobs_to_stop)

    def _tell_jobs_to_stop(self) -> None:
        """The stop thread: the jobs poll this file and stop their own processes."""
        self.context().stop_path.write_text(STOP.signal_name or 'stop')

    def _close_executor(self) -> None:
        if self.ex is None:
            return
        ex, self.ex = self.ex, None
        if STOP.requested:
            ex.drain(self._all_futures(), STOP.grace + 30.0)  # running jobs stop their nodes
        ex.close()
        try:
            self.context().stop_path.unlink()
        except FileNotFoundError:
            pass
        if self._domains:
            with open(self.logs / 'domains.jsonl', 'a') as f:
                for d in self._domains:
                    f.write(json.dumps(d) + '\n')

    def _all_futures(self) -> list:
        return [f for fs in self.futures.values() for f in fs.values()]

    def submit(self, stage: str, key: str, fn, *args, gpu: bool = False):
        assert self.ex is not None, 'a job submitted before the executor opened'
        fut = self.ex.submit(fn, *args, key=f'{stage}:{key}:{self.run_token}',
                             priority=len(STAGES) - STAGES.index(stage.split('_showcase')[0]),
                             gpu=gpu)
        self.futures.setdefault(stage, {})[key] = fut
        fut.add_done_callback(lambda _f, k=key: self._ended(k))
        return fut

    def _start_jobs(self, todo: list[str]) -> None:
        """Every job of the stages to run, submitted at once with its dependencies as futures:
        an evaluation or a policy run starts as soon as its model exists (earlier stages
        first when jobs compete for workers)."""
        p, ctx = self.profile, self.context()

        def want(stage):
            return stage in todo and self.manifest.status(stage) != DONE

        ds = self.submit('dataset', 'dataset', jobs.dataset_job, ctx) if want(
            'dataset') else None
        models = {}
        if want('models'):
            gpu = device_kind(self.device) == 'cuda'
            for m in p.models.ids:
                if not (self.models_dir / m / 'spec.json').is_file():
                    models[m] = self.submit('models', m, jobs.model_job, ctx, m,
                                            p.models.epochs(m), ds, gpu=gpu)
        if want('evaluation'):
            for m in p.models.ids:
                if not self.metrics_path(m).is_file():
                    self.submit('evaluation', m, jobs.evaluation_job, ctx, m, models.get(m))
        for stage, runs, iterations in self.policy_runs():
            if want(stage):
                for r in runs:
                    if not (self.policy_dir(r.run_name, r.seed) / 'run.json').is_file():
                        self.submit(stage, r.item, jobs.policy_job, ctx, stage, r.model_id,
                                    r.method, r.seed, iterations, r.em_config,
                                    models.get(r.model_id, ds))

    def policy_runs(self):
        """(stage, [schedule.PolicyRun], iterations) of the policy stages."""
        return schedule.policy_runs(self.profile)

    # --- progress, from the jobs' events (the client's event thread) ---------------------------
    def _on_event(self, event) -> None:
        msg = event[1] if isinstance(event, tuple) else event
        try:
            self._handle(msg)
        except Exception as e:  # noqa: BLE001 - progress must never stop the campaign
            log.warning('progress event %s: %s', msg, e)

    def record(self, **rec) -> None:
        """One line of logs/jobs.jsonl, the timeline's record (latent_campaign.timeline): this
        run's jobs (start, end, worker), their graphs' phases, compute spans, EM iterations and
        the stages' spans, written as they happen."""
        rec = {**rec, 'run': self.run_token}
        if rec['ev'] in ('campaign_start', 'stage_start', 'stage_end'):
            rec['load'] = round(os.getloadavg()[0], 2)  # what else used the cores
        with self._lock:
            with open(self.logs / 'jobs.jsonl', 'a') as f:
                f.write(json.dumps(rec) + '\n')

    def _handle(self, msg: dict) -> None:
        ev, p = msg.get('ev'), self.profile
        if ev in TIMELINE_EVENTS:
            self.record(**({k: msg[k] for k in ('ev', 'task', 't', 'iteration', 'episodes')
                            if k in msg} if ev == 'episodes' else msg))
        if ev in ('domain', 'domain_free', 'graph_up', 'graph_times'):
            with self._lock:
                self._domains.append(msg)
            return
        if ev in ('job_start', 'job_end', 'compute'):
            return
        stage, key = msg['stage'], msg['key']
        if ev == 'start':
            with self._lock:
                self._running[key] = stage
                self._begin(stage)
            if stage in self._episodes:
                self._episodes[stage].start(key, msg['total'])
            else:
                self.board.job_start(key, msg['total'], msg['unit'], stage=stage)
        elif ev == 'epoch':
            rate = 'vae_epoch' if key.startswith('VAE') else 'gan_epoch'
            self.rates.measure(rate, msg['seconds'], p.dataset.size / 1000)
            self.board.job(key, msg['epoch'], msg['text'])
            self.update_eta()
        elif ev == 'progress':
            self.board.job(key, msg['n'], msg['text'])
        elif ev == 'episodes' and stage in self._episodes:
            self._episodes[stage].feedback(key, SimpleNamespace(**msg))

    def _ended(self, key: str) -> None:
        with self._lock:
            self._running.pop(key, None)
        self.board.job_end(key)

    def _begin(self, stage: str) -> None:
        """The stage runs (in this run of the campaign) from its first job on."""
        with self._lock:
            if stage not in self._t0:
                self.manifest.start(stage)
                self._t0[stage] = time.monotonic()
                self.record(ev='stage_start', stage=stage, t=time.time())

    # --- running -----------------------------------------------------------------------------
    def run(self, only: list[str] | None = None) -> int:
        todo = [s for s in STAGES if (only is None or s in only)]
        self.record(ev='campaign_start', t=time.time(), profile=self.profile.name,
                    workers=self.jobs, stages=todo)
        board = self.board
        board.campaign(len(todo))
        for stage, runs, iterations in self.policy_runs():
            self._episodes[stage] = EpisodeJobs(
                board, self.rates,
                f'{method_rate(stage)}_episode/b{self.profile.em.batch_size}',
                {r.item: iterations * self.profile.em.batch_size for r in runs},
                self.jobs, self.update_eta)
            self._episodes[stage].stage = stage
        t_run = time.monotonic()
        self._projected = projected(
            self.profile, self.rates, self.jobs, stages=[
                s for s in todo if self.manifest.status(s) != DONE], item_done=self._item_done)
        interrupted = ''
        try:
            for stage in todo:
                if STOP.requested:
                    interrupted = interrupted or 'before ' + stage
                    break
                if self.manifest.status(stage) == DONE:
                    board.write(f'[campaign] {stage}: done already (skipped)')
                    board.stage_done()
                    continue
                self._begin(stage)
                self._stage = stage
                self.update_eta()
                try:
                    with STOP.raising():
                        if self.ex is None and stage in JOB_STAGES:
                            self._open_executor()
                            self._start_jobs(todo)
                        info = getattr(self, f'stage_{stage}')() or {}
                except Exception as e:
                    if isinstance(e, Interrupted) or STOP.requested:
                        interrupted = self.mark_interrupted() or stage
                        break
                    if not isinstance(e, (StageError, RuntimeError, TimeoutError, OSError,
                                          ValueError)):
                        raise
                    self.manifest.fail(stage, time.monotonic() - self._t0[stage],
                                       f'{type(e).__name__}: {e}')
                    with open(self.logs / 'campaign.log', 'a') as f:
                        f.write(f'stage {stage} failed:\n{traceback.format_exc()}\n')
                    board.write(f'[campaign] stage {stage} FAILED: {e}\n'
                                f'[campaign] finished stages are kept; re-run the same '
                                f'command to resume at {stage} (logs in {self.logs})')
                    return 1
                finally:
                    self._stage = ''
                seconds = time.monotonic() - self._t0[stage]
                with self._lock:
                    self.manifest.finish(stage, seconds, **info)
                self.record(ev='stage_end', stage=stage, t=time.time(), seconds=seconds)
                self._measure_records()
                board.end_stage()
                board.write(f'[campaign] {stage}: done in {seconds:.1f} s')
                board.stage_done()
        finally:
            board.close()
            self._close_executor()
            if STOP.requested:
                STOP.wait_stopped()
            self._measure_records()
            self.rates.save()
            try:
                self.time_table(time.monotonic() - t_run)
            except Exception as e:  # noqa: BLE001 - the table must never fail the campaign
                log.warning('time table: %s', e)
        if interrupted:
            print(self.resume_line(interrupted), file=sys.stderr, flush=True)
            return 130
        print(f'[campaign] all stages done; report: {self.folder / "report" / "report.md"}')
        return 0

    def _item_done(self, stage: str, item: str) -> bool:
        """The item's output is there: the campaign submits no job for it (_start_jobs)."""
        if stage == 'models':
            return (self.models_dir / item / 'spec.json').is_file()
        if stage == 'evaluation':
            return self.metrics_path(item).is_file()
        run_name, seed = item.rsplit('/', 1)
        return (self.policy_dir(run_name, int(seed)) / 'run.json').is_file()

    def _measure_records(self) -> None:
        """This run's rates from its timeline records (latent_campaign.timeline)."""
        try:
            recs = load_records(self.logs / 'jobs.jsonl', self.run_token)
            for key, (sec, units) in measured_rates(recs, self.profile).items():
                self.rates.set(key, sec, units)
        except (OSError, KeyError, ValueError, TypeError) as e:
            log.warning('rates from the timeline: %s', e)

    def time_table(self, wall: float) -> None:
        """Projected vs measured time per stage of this run (one table) and the ratios
        (measured / projected) in the manifest's 'timing'."""
        sim = getattr(self, '_projected', None)
        stages = self.manifest.data['stages']
        measured = {s: float(stages[s]['seconds']) for s in STAGES
                    if s in self._t0 and 'seconds' in stages[s]}
        if not measured:
            return
        proj = {s: b - a for s, (a, b) in sim['stages'].items()} if sim else {}
        if sim and all(s in measured for s in sim['stages']):
            measured['campaign'], proj['campaign'] = wall, sim['wall']
        lines, ratios = comparison_table(proj, measured)
        ref = self.rates.reference_source
        print('\n'.join([f'[campaign] time by stage, projected at start vs measured (stages '
                         f'overlap; campaign: the wall time of this run; rates: this '
                         f"machine's file {self.rates.path} where it has them, else the "
                         f'{ref})'] + lines), flush=True)
        self.manifest.data['timing'] = {
            'projected_s': {k: round(v, 1) for k, v in proj.items()},
            'measured_s': {k: round(v, 1) for k, v in measured.items()},
            'ratio_measured_to_projected': {k: round(v, 3) for k, v in ratios.items()},
            'machine': describe_machine(this_machine()), 'workers': self.jobs,
            'reference': ref}
        with self._lock:
            self.manifest.save()

    def mark_interrupted(self) -> str:
        """Every stage that was running is 'interrupted' (not failed), with its items that were
        running; returns their names ('models', 'evaluation and policies')."""
        with self._lock:
            running = dict(self._running)
            stages = [s for s in STAGES if s in self._t0 and self.manifest.status(s) == RUNNING]
            self._interrupted_items = list(running)
            for s in stages:
                self.manifest.interrupt(s, time.monotonic() - self._t0.get(s, time.monotonic()),
                                        STOP.signal_name,
                                        [k for k, st in running.items() if st == s])
        return ' and '.join(stages)

    def resume_line(self, where: str) -> str:
        items = self._interrupted_items
        return (f'[campaign] interrupted by {STOP.signal_name or "a signal"} during {where}'
                + (f' ({", ".join(items)} stopped; the rerun resumes each from its last '
                   f'checkpoint)' if items else '')
                + f'; finished work is kept. Resume with: {self.resume_command}')

    def hard_stopped(self, signal_name: str) -> None:
        """Second signal (processes.Stopper.hard_stop): record, say how to resume."""
        where = self.mark_interrupted() or self._stage or 'the campaign'
        os.write(2, (self.resume_line(where) + '\n').encode())

    def update_eta(self, stage_seconds: float | None = None) -> None:
        """ETA of the stage (``stage_seconds`` when the stage knows it) and of the campaign
        (plus the projected seconds of every later long stage that is not done)."""
        stage = self._stage
        proj = projection(self.profile, self.rates, self.jobs)
        if stage_seconds is None and stage in proj:
            full, _ = proj[stage]
            stage_seconds = None if full is None else max(
                0.0, full - (time.monotonic() - self._t0.get(stage, time.monotonic())))
        later = [s for s in STAGES[STAGES.index(stage) + 1:]] if stage else []
        rest = {s: proj[s][0] for s in later if s in proj and self.manifest.status(s) != DONE}
        total = None if stage_seconds is None else stage_seconds + sum(
            v for v in rest.values() if v is not None)
        self.board.eta(stage_seconds, total, [s for s, v in rest.items() if v is None])

    def _wait(self, stage: str, unit: str, on_done=None) -> dict[str, dict]:
        """The results of the stage's jobs, as they complete (the stage bar counts them, or
        ``on_done(result)``); a job that failed after its retries fails the stage with its
        reason."""
        pending = dict(self.futures.get(stage, {}))
        ended = [k for k, f in pending.items() if f.done()]
        self.board.stage(stage, self._stage_total(stage),
                         self._stage_total(stage) - len(pending) + len(ended), unit)
        results: dict[str, dict] = {}
        while pending:
            for k in [k for k, f in pending.items() if f.done()]:
                f = pending.pop(k)
                if f.status != 'finished':
                    exc = f.exception() if f.status == 'error' else f.status
                    raise StageError(f'{stage} job {k} failed: {type(exc).__name__}: {exc}')
                res = f.result()
                if res.get('interrupted'):
                    STOP.check()
                    raise Interrupted(res['interrupted'])
                results[k] = res
                if on_done is not None:
                    on_done(res)
                if k not in ended:
                    self.board.item_done()
            if pending:
                time.sleep(0.2)
        return results

    def _stage_total(self, stage: str) -> int:
        p = self.profile
        if stage == 'dataset':
            return 1
        if stage in ('models', 'evaluation'):
            return len(p.models.ids)
        return next(len(r) for s, r, _ in self.policy_runs() if s == stage)

    # --- stages ------------------------------------------------------------------------------
    def stage_dataset(self):
        res = self._wait('dataset', 'data set')
        return {'size': res['dataset']['size'] if res else self.profile.dataset.size}

    def stage_models(self):
        self._wait('models', 'model')
        return {'models': list(self.profile.models.ids)}

    def stage_evaluation(self):
        res = self._wait('evaluation', 'model')
        bags = sorted(r['bag'] for r in res.values() if 'bag' in r)
        return {'models': list(self.profile.models.ids), **({'bags': bags} if bags else {})}

    def _policy_stage(self, stage: str):
        episode_jobs = self._episodes[stage]

        def on_done(r: dict) -> None:
            episode_jobs.left.pop(r['key'], None)
            episode_jobs.eta()

        res = self._wait(stage, 'run', on_done=on_done)
        if not res:
            return {}
        best: dict = max((r['best'] for r in res.values() if r.get('best')),
                         key=lambda b: b['reward'], default={})
        shown = {}
        if best:
            fut = self.submit(stage + '_showcase', 'showcase', jobs.showcase_job,
                              self.context(), stage, best)
            while not fut.done():
                time.sleep(0.2)
            if fut.status != 'finished':
                raise StageError(f'{stage} showcase failed: {fut.exception()}')
            shown = fut.result()
            if shown.get('interrupted'):
                raise Interrupted(shown['interrupted'])
        return {'bags': sorted(r['bag'] for r in res.values() if 'bag' in r),
                'showcase': shown, 'workers': self.jobs}

    def stage_policies(self):
        return self._policy_stage('policies')

    def stage_baseline(self):
        if not self.profile.baseline.enabled:
            return {'skipped': True}
        return self._policy_stage('baseline')

    def stage_faithful_em(self):
        """The EM configurations of the profile's faithful_em.configs (em_trainer.em
        .em_config_overrides: 'paper', eqs. (5)/(6) as written, or one change at a time) on
        every model, for the profile's faithful_em.seeds: does the model ranking survive the tuned
        defaults?"""
        if not self.profile.faithful_em.seeds:
            return {'skipped': True}
        return self._policy_stage('faithful_em')

    def stage_analysis(self):
        # deferred: the report imports scipy (~1.4 s, through latent_campaign.findings: python
        # -c after importing this module, median of 5 runs under load), which only the analysis
        # and report stages need, not campaign --help, --print-config or a resumed run's start
        from latent_campaign.report import analyse
        analysis = analyse(self.folder, self.profile)
        write_json(self.folder / 'metrics' / 'analysis.json', analysis)
        return {}

    def stage_report(self):
        from latent_campaign.report import write_report  # deferred: scipy (stage_analysis)
        replay = replay_campaign(self.folder)
        write_json(self.folder / 'report' / 'replay.json', replay)
        bad = [r for r in replay['evaluations'] + replay['curves'] if r['status'] == 'mismatch']
        path = write_report(self.folder, self.profile)
        if bad:
            raise StageError(f'offline replay of the bags disagrees with the online results '
                             f'for {[r.get("model_id") or r.get("run_id") for r in bad]}')
        return {'report': str(path), 'replayed': len(replay['evaluations']) +
                len(replay['curves'])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    which = ap.add_mutually_exclusive_group()
    which.add_argument('--profile', choices=profile_names(),
                       help='a shipped profile (config/profiles/<name>.yaml; default quick)')
    which.add_argument('--config', metavar='FILE',
                       help='a profile YAML file (may start from a shipped one with base:)')
    ap.add_argument('--set', dest='overrides', action='append', default=[],
                    metavar='KEY=VALUE',
                    help='override one value of the profile, a dotted key and a YAML value '
                         '(em.iterations=50, policies.seeds=[0,1]); repeatable, in order')
    ap.add_argument('--print-config', action='store_true',
                    help='print the resolved configuration (YAML) and exit')
    ap.add_argument('--output', help='campaign folder (default: runs/<profile name>)')
    ap.add_argument('--stages', nargs='+', choices=STAGES, help='run only these stages')
    ap.add_argument('--fresh', action='store_true',
                    help='delete the campaign folder first (everything in it is lost)')
    ap.add_argument('--jobs', type=int, default=2,
                    help='workers of the embedded cluster (jobs at a time)')
    ap.add_argument('--executor', choices=['local'], default='local',
                    help='local: an embedded Dask LocalCluster on 127.0.0.1 (default)')
    ap.add_argument('--scheduler', metavar='tcp://HOST:PORT',
                    help='run the jobs on this running Dask cluster instead (its workers must '
                         'see the campaign folder at the same path)')
    ap.add_argument('--retries', type=int, default=2,
                    help='times a failed job is run again (a lost worker: up to '
                         'distributed.scheduler.allowed-failures, 3)')
    ap.add_argument('--device', default='auto', help='torch device: auto (GPU when present), '
                                                     'cpu, cuda')
    ap.add_argument('--log-level', default='WARNING')
    ap.add_argument('--grace', type=float, default=5.0,
                    help='seconds a stopped child gets after SIGINT before SIGKILL')
    args = ap.parse_args(argv)
    try:
        profile = load_profile(config=args.config,
                               name=None if args.config else args.profile or 'quick',
                               overrides=args.overrides)
    except ConfigError as e:
        print(f'[campaign] configuration: {e}', file=sys.stderr)
        return 2
    if args.print_config:
        print(profile.to_yaml(), end='')
        return 0
    STOP.install(grace=args.grace)  # Ctrl-C / SIGTERM from here on: a clean stop, exit 130
    logging.basicConfig(level=args.log_level, format='%(levelname)s %(name)s: %(message)s')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range()  # loopback only
    folder = Path(args.output or f'runs/{profile.name}')
    if args.fresh and folder.exists():
        shutil.rmtree(folder)
    print(f'[campaign] profile {profile.name} -> {folder} (ROS namespace /{folder.name}, '
          f'stages: {", ".join(args.stages or STAGES)})')
    try:
        camp = Campaign(profile, folder, jobs=args.jobs, device=args.device,
                        scheduler=args.scheduler, retries=args.retries)
    except ValueError as e:
        print(f'[campaign] {e}', file=sys.stderr)
        return 2
    camp.resume_command = ' '.join(
        ['campaign', *(['--config', args.config] if args.config else
                       ['--profile', args.profile or 'quick']),
         *[f'--set {shlex.quote(o)}' for o in args.overrides], '--output', str(folder)]
        + (['--stages', *args.stages] if args.stages else [])
        + ([f'--jobs {args.jobs}'] if args.jobs != 2 else [])
        + ([f'--device {args.device}'] if args.device != 'auto' else [])
        + ([f'--scheduler {args.scheduler}'] if args.scheduler else []))
    STOP.on_hard_stop = camp.hard_stopped
    for line in projection_lines(profile, camp.rates, args.jobs):
        print(line, flush=True)
    return camp.run(args.stages)


if __name__ == '__main__':
    sys.exit(main())
