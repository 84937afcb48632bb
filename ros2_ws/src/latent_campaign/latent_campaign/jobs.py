"""The campaign's units of work as jobs that run on a Dask worker (latent_campaign.executor).

Each job has explicit inputs (its arguments: the :class:`JobContext`, the item, the results of
the jobs it depends on) and outputs (files in the campaign folder plus a small dict it returns):

- :func:`dataset_job`     the demonstration data set (``build_demonstrations``)
- :func:`model_job`       one generative model (``train_generative_model``; resumes from the
                          checkpoint in its model folder when a retry starts it again)
- :func:`evaluation_job`  one model scored by an ``evaluator`` node in a graph of its own
- :func:`policy_job`      one EM policy run (model or baseline, seed) by an ``em_trainer``
                          node in a graph of its own (resumes from the run's checkpoints)
- :func:`showcase_job`    a stage's best episode executed as a motion on a simulator

A job that needs a graph starts its own node processes on its worker (the graphs
``evaluation``, ``training`` and ``simulation`` of latent_policy_bringup.graphs: ``yumi_sim``,
``trajectory_generator``, ``evaluator`` / ``em_trainer``, a ``lifecycle_manager`` that brings
those managed nodes up in that order and down in reverse, and a ``bag_recorder``) under the
namespace ``/<campaign>/<job>`` on a ROS_DOMAIN_ID of its own (:func:`domain_slot`), with
LOCALHOST discovery; its bag is ``bags/<stage>_<item>_<k>`` (k: the attempt) in the campaign
folder.  Progress goes to the client as Dask events (:func:`emit`); a stop request of the client
is a file in the campaign folder that every job polls (:class:`JobStop`).
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
import functools
import logging
import os
from pathlib import Path
import resource
import subprocess
import threading
import time

from latent_campaign.profiles import Profile
from latent_campaign.progress import TrainingLogTail
from latent_policy_bringup.graphs import GRAPHS
from latent_policy_commander.processes import (
    STOP,
    Interrupted,
    executable_path,
    start_child,
    stop_children,
)
from latent_policy_common import graph_contract as gc
from latent_policy_common.domains import claim_domain_id
from latent_policy_common.files import read_json, write_json

# Two kinds of import stay in the functions that use them:
# - distributed ('deferred: dask logging'): dask reads DASK_LOGGING__DISTRIBUTED when it is
#   first imported, and the campaign imports this module before latent_campaign.executor sets
#   it (executor._quiet);
# - the commander ('deferred: ROS-free campaign'): it imports rclpy and the message packages,
#   while the campaign process, which imports this module, runs without them (docs/design.md;
#   LP_BLOCK_ROS=1 runs of the campaign's tests); only a job on a worker talks to a graph.

log = logging.getLogger(__name__)

class JobError(RuntimeError):
    """A job failed for a reason of its own (not a lost worker): the stage fails with it."""


@dataclass(frozen=True)
class JobContext:
    """What every job of one campaign run needs (picklable: it travels to the workers)."""
    folder: str          # the campaign folder, absolute: shared by every worker
    profile: Profile
    device: str
    name: str            # the campaign's ROS namespace
    domain_base: int     # first ROS_DOMAIN_ID the domain allocator tries
    run_token: str       # this run of the campaign (stop file, event topic)
    grace: float = 5.0

    @property
    def root(self) -> Path:
        return Path(self.folder)

    @property
    def stop_path(self) -> Path:
        return self.root / f'.stop-{self.run_token}'

    @property
    def topic(self) -> str:
        return f'lp-campaign-{self.run_token}'


# --- stop, progress ------------------------------------------------------------------------
class JobStop:
    """The job's stop: the client's stop file (or a signal to this worker process itself)."""

    def __init__(self, ctx: JobContext):
        self.path = ctx.stop_path
        self.signal_name = 'SIGINT'
        self.grace = ctx.grace

    @property
    def requested(self) -> bool:
        return STOP.requested or self.path.exists()

    def check(self) -> None:
        if self.requested:
            raise Interrupted(self.signal_name)


_WORKER = None  # this process's Dask worker, for events sent from the graph's threads
_TASK = ''  # the Dask key of the job this worker runs (one thread per worker: one at a time)


def emit(ctx: JobContext, **msg) -> None:
    """A progress event to the client (``Client.subscribe_topic``), from any thread of the job
    (a task's feedback callbacks run on the graph's executor threads); outside a worker: none.
    Each event names its job's Dask key (``task``)."""
    global _WORKER
    try:
        from distributed import get_worker  # deferred: dask logging (module top)
        _WORKER = get_worker()
    except (ImportError, ValueError):
        pass
    if _WORKER is not None:
        _WORKER.log_event(ctx.topic, {'task': _TASK, **msg})


def _current_task() -> str:
    try:
        from distributed import get_worker  # deferred: dask logging (module top)
        return str(get_worker().get_current_task())
    except (ImportError, ValueError, KeyError):
        return ''


# --- domain ids ------------------------------------------------------------------------------
@contextmanager
def domain_slot(base: int):
    """A ROS_DOMAIN_ID no other graph on this host holds: ``base``, ``base + 1``, ...
    (latent_policy_common.domains: an exclusive ``flock`` per id under LP_DOMAIN_LOCK_DIR,
    default /tmp/lp-ros-domains, shared with the tests and deploy).  The lock goes with its
    holders: the job's node processes inherit the locked descriptor, so an id is free again only
    when the job and every node it started have exited (a SIGKILLed worker's orphaned nodes keep
    it until they are gone).  Yields (domain id, the locked fd to pass to children)."""
    try:
        claim = claim_domain_id(base)
    except RuntimeError as e:
        raise JobError(str(e)) from e
    try:
        yield claim.domain_id, claim.fd
    finally:
        claim.release()


# --- CLI children ------------------------------------------------------------------------------
def run_cli(ctx: JobContext, stop: JobStop, package: str, exe: str, args: list[str],
            log_name: str, on_poll=None) -> None:
    """Run an installed CLI (own process group, PR_SET_PDEATHSIG) into logs/<log_name>.log;
    ``on_poll()`` every 0.5 s.  A stop stops it (SIGINT, SIGKILL after the grace period) and
    raises Interrupted; a non-zero exit raises JobError with the log's tail."""
    stop.check()
    logs = ctx.root / 'logs'
    logs.mkdir(exist_ok=True)
    cmd = [str(executable_path(package, exe))] + args
    with open(logs / f'{log_name}.log', 'ab') as out:
        out.write(f'$ {" ".join(cmd)}\n'.encode())
        out.flush()
        proc = start_child(cmd, stdout=out, stderr=subprocess.STDOUT)
        try:
            while True:
                try:
                    rc = proc.wait(0.5)
                    break
                except subprocess.TimeoutExpired:
                    if on_poll is not None:
                        on_poll()
                    stop.check()
        except BaseException:
            stop_children([proc], stop.grace)
            raise
    if rc != 0:
        stop.check()  # stopped by the signal: interrupted, not failed
        tail = (logs / f'{log_name}.log').read_text(errors='replace')[-1500:]
        raise JobError(f'{exe} exited with {rc}:\n{tail}')


def _interruptible(fn):
    """A job stopped by the client's stop returns {'interrupted': ...} (not an exception:
    Dask would retry it)."""
    @functools.wraps(fn)
    def wrapper(ctx, *args, **kw):
        global _TASK
        _TASK = _current_task()
        # The job's span on its worker, for the timeline (latent_campaign.timeline).
        emit(ctx, ev='job_start', pid=os.getpid(), t=time.time())
        cpu0 = _cpu_seconds()
        status = 'failed'
        try:
            JobStop(ctx).check()  # a stopping campaign starts nothing (a rescheduled job)
            res = fn(ctx, *args, **kw)
            status = 'done'
            return res
        except Interrupted as e:
            status = 'interrupted'
            return {'interrupted': str(e)}
        finally:
            emit(ctx, ev='job_end', status=status, t=time.time(),
                 cpu_s=_cpu_seconds() - cpu0)
    return wrapper


def _cpu_seconds() -> float:
    """CPU seconds of this worker process and of its children that have exited (a job's CLI
    and node processes, reaped when the job stops them)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


# --- jobs ----------------------------------------------------------------------------------------
@_interruptible
def dataset_job(ctx: JobContext) -> dict:
    p, out = ctx.profile, ctx.root / 'dataset'
    if (out / 'metadata.json').is_file():
        meta = read_json(out / 'metadata.json')
        if (meta.get('size') == p.dataset.size and meta.get('seed') == p.seed
                and meta.get('planner_name', 'v1') == p.dataset.planner):
            return {'size': meta['size']}
        raise JobError(f'{out} holds another data set (size {meta.get("size")}, planner '
                       f'{meta.get("planner_name", "v1")})')
    emit(ctx, ev='start', stage='dataset', key='dataset', total=0, unit='')
    t0 = time.time()
    run_cli(ctx, JobStop(ctx), 'yumi_sim_bridge', 'build_demonstrations',
            ['--output', str(out), '--size', str(p.dataset.size), '--seed', str(p.seed),
             '--planner', p.dataset.planner, '--no-progress'], 'dataset')
    emit(ctx, ev='compute', t0=t0, t1=time.time(), units=p.dataset.size)
    return {'size': p.dataset.size}


@_interruptible
def model_job(ctx: JobContext, model_id: str, epochs: int, _dataset=None) -> dict:
    p, models = ctx.profile, ctx.root / 'models'
    if (models / model_id / 'spec.json').is_file():
        return {'model_id': model_id}
    log = TrainingLogTail(models / model_id / 'training_log.csv')
    emit(ctx, ev='start', stage='models', key=model_id, total=epochs, unit='epoch')
    t0, trained = time.monotonic(), [0.0]
    span: list[float] = []  # wall time of the first epoch's start and the last epoch's end

    def poll() -> None:
        for row in log.rows():
            now = time.time()
            span[:] = [span[0] if span else now - float(row['seconds']), now]
            trained[0] += float(row['seconds'])
            loss = ('loss', 'kl') if 'loss' in row else ('g_loss', 'd_real')
            emit(ctx, ev='epoch', stage='models', key=model_id, epoch=int(row['epoch']),
                 seconds=float(row['seconds']),
                 text=' '.join(f'{k} {float(row[k]):.4g}' for k in loss))

    run_cli(ctx, JobStop(ctx), 'generative_models', 'train_generative_model',
            ['--dataset', str(ctx.root / 'dataset'), '--model', model_id,
             '--output', str(models), '--profile', p.models.train_config,
             '--epochs', str(epochs), '--seed', str(p.seed),
             '--device', ctx.device, '--threads', '1', '--no-progress'],
            f'train_{model_id}', on_poll=poll)
    poll()
    if span:
        emit(ctx, ev='compute', t0=span[0], t1=span[1], units=trained[0])
    return {'model_id': model_id, 'start_seconds': time.monotonic() - t0 - trained[0]}


def new_bag(root: Path, name: str) -> Path:
    """bags/<name>_<k>, a fresh one per attempt: a killed attempt's bag stays as it was."""
    bags = root / 'bags'
    bags.mkdir(exist_ok=True)
    k = 0
    while (bags / f'{name}_{k}').exists():
        k += 1
    return bags / f'{name}_{k}'


@contextmanager
def job_graph(ctx: JobContext, job: str, stop: JobStop, graph: str):
    """A graph of its own for one job: the nodes of ``GRAPHS[graph]`` (latent_policy_bringup:
    each with its parameter file and the graph's overrides; its bag recorder into a fresh
    bags/<job>_<k>, started with the nodes: :func:`recording`) on a domain id of its own,
    namespace /<campaign>/<job>; node logs in logs/<job>/.  The managed nodes start with
    ``autostart`` false: the graph's ``lifecycle_manager`` configures, then activates, them in
    the graph's order before its :class:`~latent_policy_commander.commander.Commander` is
    yielded (a refused transition is a JobError naming the node), and shuts them down in
    reverse order when the job's body ends normally.  Stopped (SIGINT, SIGKILL after the grace
    period) when the job ends, however it ends."""
    # deferred: ROS-free campaign (module top)
    from latent_policy_commander.commander import Commander, GoalFailed
    from latent_policy_commander.graph import Graph
    p, spec = ctx.profile, GRAPHS[graph]
    bag = new_bag(ctx.root, job)
    values = {'execution_mode': p.simulator.execution_mode, 'seed': p.seed, 'device': ctx.device,
              'models_dir': str(ctx.root / 'models'), 'results_root': ctx.folder,
              'bag_path': str(bag)}
    with domain_slot(ctx.domain_base) as (dom, fd):
        emit(ctx, ev='domain', job=job, domain_id=dom, host=os.uname().nodename,
             pid=os.getpid(), t=time.time())
        g = Graph(f'{ctx.name}/{job}', dom, ctx.root / 'logs' / job, stop=stop, pass_fds=(fd,))
        t0 = time.monotonic()
        try:
            g.add_graph(spec, values)
            tasks = Commander(g, grace=stop.grace)
            tasks.recorder_started(bag, spec.node('bag_recorder').parameters['topics'])
            try:
                tasks.lifecycle_up()
            except GoalFailed as e:
                raise JobError(f'{job}: {e.message}') from e
            yield tasks
            try:  # (not after a failure or a stop: those close the graph at once)
                tasks.lifecycle_down()
            except GoalFailed as e:  # the job's outputs are written: its graph just closes
                log.warning('%s: lifecycle shutdown: %s', job, e.message)
        finally:
            t1, closing = time.monotonic(), time.time()
            g.close()
            emit(ctx, ev='graph_times', job=job, open_s=t1 - t0,
                 close_s=time.monotonic() - t1, t=closing)
            emit(ctx, ev='domain_free', job=job, domain_id=dom, host=os.uname().nodename,
                 t=time.time())


def recording(ctx: JobContext, tasks, job: str) -> Path:
    """Once the job's nodes are ready: until the bag recorder job_graph started subscribed to
    its topics; its bag."""
    try:
        tasks.wait_for_recorder()
    except TimeoutError as e:
        raise JobError(str(e)) from e
    emit(ctx, ev='graph_up', job=job, t=time.time())
    assert tasks.bag is not None, 'job_graph was given no topics'
    return tasks.bag


@_interruptible
def evaluation_job(ctx: JobContext, model_id: str, _model=None) -> dict:
    # deferred: ROS-free campaign (module top)
    from latent_policy_commander.commander import EVALUATE, GoalFailed
    stop = JobStop(ctx)
    if (ctx.root / 'metrics' / f'{model_id}.json').is_file():
        return {'model_id': model_id}
    emit(ctx, ev='start', stage='evaluation', key=model_id, total=0, unit='')
    t0 = time.monotonic()
    job = f'evaluation_{model_id}'
    with job_graph(ctx, job, stop, 'evaluation') as tasks:
        tasks.wait_until_ready(EVALUATE, 120.0)
        bag = recording(ctx, tasks, job)
        try:
            res = tasks.evaluate(model_id, str(ctx.root / 'dataset'), str(ctx.root / 'metrics'),
                                 ctx.profile.evaluation, on_feedback=lambda f: emit(
                                     ctx, ev='progress', stage='evaluation', key=model_id, n=0,
                                     text=f'{f["stage"]} {f["progress"]:.0%}'))
        except GoalFailed as e:
            raise JobError(f'evaluation of {model_id} failed: {e.message}') from e
        # The recorder lags the evaluator on the large sample records (precision/recall's
        # generated set is one message of MBs): stop it once it holds the metrics and every
        # record (a bag that lost one could not be replayed).
        tasks.stop_recording({gc.METRICS.name: 1,
                             gc.EVALUATION_SAMPLES.name: res['samples_published']})
    return {'model_id': model_id, 'bag': bag.name, 'seconds': time.monotonic() - t0}


@_interruptible
def policy_job(ctx: JobContext, stage: str, model_id: str, method: str, seed: int,
               iterations: int, em_config: str = '', _model=None) -> dict:
    """One policy run; writes policies/<run name>/<seed>/run.json and returns it with the
    run's best episode (for the stage's showcase)."""
    # deferred: ROS-free campaign (module top)
    from latent_policy_commander.commander import TRAIN_POLICY, GoalFailed
    p, stop = ctx.profile, JobStop(ctx)
    run_name = gc.run_name(model_id, em_config)
    key = gc.run_id(model_id, em_config, seed)
    out = ctx.root / 'policies' / run_name / str(seed)
    if (out / 'run.json').is_file():
        return {'key': key, 'run': read_json(out / 'run.json'), 'best': {}}
    emit(ctx, ev='start', stage=stage, key=key, total=iterations, unit='iteration')
    job = f'{stage}_{run_name}_{seed}'
    best: dict = {}
    lock = threading.Lock()

    def on_episode(ep: dict) -> None:
        with lock:
            if ep['reward'] > best.get('reward', -1.0):
                best.update({k: ep[k] for k in ('reward', 'scene_seed', 'run_id', 'trajectory',
                                                'task_state')})

    with job_graph(ctx, job, stop, 'training') as tasks:
        tasks.wait_until_ready(TRAIN_POLICY, 120.0)
        bag = recording(ctx, tasks, job)
        try:
            res = tasks.train_policy(
                method, model_id, seed, iterations, p.em.batch_size, p.em.reward_target,
                str(out), em_config, on_episode=on_episode, on_feedback=lambda f: emit(
                    ctx, ev='episodes', stage=stage, key=key, t=time.time(), **f))
        except GoalFailed as e:
            raise JobError(f'policy training {key} failed: {e.message}') from e
        run = {'model_id': model_id, 'method': method, 'seed': seed,
               'em_config': em_config or gc.EM_CONFIG_TUNED,
               **{k: res[k] for k in ('max_average_reward', 'mean_rewards', 'success_rates',
                                      'episodes', 'episodes_to_target')},
               'reward_target': p.em.reward_target}
        write_json(out / 'run.json', run)
        tasks.stop_recording({gc.EPISODES.name: res['episodes_seen']})
    with lock:
        return {'key': key, 'run': run, 'best': dict(best), 'bag': bag.name}


@_interruptible
def showcase_job(ctx: JobContext, stage: str, best: dict) -> dict:
    """The stage's best episode as a robot would show it, into bags/<stage>_showcase_<k>: the
    scene's camera image (640 x 480), then its trajectory as a motion (a joint state per
    0.1 s)."""
    # deferred: ROS-free campaign (module top)
    from latent_policy_commander.commander import SHOWCASE, GoalFailed
    if 'trajectory' not in best:
        return {}
    stop = JobStop(ctx)
    job = f'{stage}_showcase'
    with job_graph(ctx, job, stop, 'simulation') as tasks:
        tasks.wait_until_ready(SHOWCASE, 60.0)
        recording(ctx, tasks, job)
        try:
            reward = tasks.showcase(best['scene_seed'], best['trajectory'], best['task_state'])
        except GoalFailed as e:
            raise JobError(f'showcase {e.task} failed: {e.message}') from e
        tasks.stop_recording()
    return {'run_id': best['run_id'], 'scene_seed': int(best['scene_seed']),
            'reward': reward}


def shared_folder_probe(path: str, token: str) -> str:
    """Run on every worker: the token the client wrote into the campaign folder, as read here
    ('' when the file is not there)."""
    try:
        return Path(path).read_text()
    except OSError:
        return ''
