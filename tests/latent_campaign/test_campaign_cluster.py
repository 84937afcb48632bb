"""The campaign on a real multi-process Dask cluster: ``dask scheduler`` and two
``dask worker`` processes started here on 127.0.0.1, the tiny profile's dataset, models,
evaluation and policies stages through ``campaign --scheduler`` (the data set and the trained
models come from the session's reference campaign, as a resumed campaign finds them: their jobs
still go through the cluster and find their items done); one worker process is
SIGKILLed in the middle of a policy job: the job runs again, resumes from its checkpoint and
the campaign finishes with results the bags replay.  Every socket the scheduler, nannies and
workers hold is on loopback, and no two graphs that ran at the same time shared a domain id.
One cluster and one campaign for all of it."""
from __future__ import annotations

import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import threading
import time

import pytest

from latent_policy_commander.processes import clean_fastdds_shm, executable_path
from lp_testing import campaign_results

pytestmark = pytest.mark.slow

STAGES = ('dataset', 'models', 'evaluation', 'policies')


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for t in Path(f'/proc/{pid}/task').iterdir()
                for c in (t / 'children').read_text().split()]
    except (FileNotFoundError, ProcessLookupError):
        return []


def _tree(pids) -> set[int]:
    out, todo = set(), list(pids)
    while todo:
        p = todo.pop()
        if p not in out:
            out.add(p)
            todo += _children(p)
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
    except (FileNotFoundError, ProcessLookupError):
        return ''


def _local_addresses(pids) -> dict[int, set[tuple[str, str, int]]]:
    """pid -> (table, local address in the kernel's hex, local port) of its inet sockets: the
    socket inodes of its fds looked up in its network namespace's tcp/tcp6/udp/udp6 tables."""
    out = {}
    for pid in pids:
        try:
            inodes = {os.readlink(f'/proc/{pid}/fd/{fd}')[8:-1]
                      for fd in os.listdir(f'/proc/{pid}/fd')
                      if os.readlink(f'/proc/{pid}/fd/{fd}').startswith('socket:[')}
        except (FileNotFoundError, ProcessLookupError):
            continue
        addrs = set()
        for table in ('tcp', 'tcp6', 'udp', 'udp6'):
            try:
                lines = Path(f'/proc/{pid}/net/{table}').read_text().splitlines()[1:]
            except (FileNotFoundError, ProcessLookupError):
                continue
            for line in lines:
                f = line.split()
                if f[9] in inodes:
                    ip, port = f[1].split(':')
                    addrs.add((table, ip, int(port, 16)))
        out[pid] = addrs
    return out


LOOPBACK = {'0100007F',  # 127.0.0.1
            '0000000000000000FFFF00000100007F',  # ::ffff:127.0.0.1
            '00000000000000000000000001000000'}  # ::1


def _off_loopback(socks, rtps_ports) -> list:
    """The sockets that break the rule: every TCP socket (Dask: scheduler, nannies, workers,
    their HTTP servers) on loopback; every UDP socket (the DDS participant of a job's client
    node in a worker process) on loopback, except the ephemeral send sockets rmw_fastrtps adds
    under LOCALHOST discovery (config/fastdds_localhost.xml): kernel-assigned ports.  Which of a
    process's UDP sockets are DDS receive sockets is checked by tests/hardening/test_network.py
    for every node type; here ``rtps_ports`` excludes only ports that must never be off
    loopback (empty: an ephemeral send port may land in any domain's RTPS range)."""
    lo, hi = (int(v) for v in Path('/proc/sys/net/ipv4/ip_local_port_range').read_text().split())
    bad = []
    for table, ip, port in socks:
        if ip in LOOPBACK or (table.startswith('tcp') and port == 0):  # 0: not bound yet
            continue
        if table.startswith('udp') and lo <= port <= hi and port not in rtps_ports:
            continue
        bad.append((table, ip, port))
    return bad


def test_embedded_cluster_listens_on_loopback_only():
    """The default executor: scheduler, nannies and worker processes (and their HTTP servers)
    all on 127.0.0.1."""
    from latent_campaign.executor import Executor
    ex = Executor(None, 2)
    try:
        assert ex.scheduler.startswith('tcp://127.0.0.1:'), ex.scheduler
        pids = _tree([os.getpid()])
        socks = _local_addresses(pids)
        workers = ex.client.scheduler_info(n_workers=-1)['workers']
        assert len(workers) == 2 and all(w.startswith('tcp://127.0.0.1:') for w in workers)
        listening = [s for v in socks.values() for s in v if s[0].startswith('tcp')]
        assert len(listening) >= 5, socks  # scheduler, HTTP, 2 nannies, 2 workers, links
        assert not _off_loopback({s for v in socks.values() for s in v}, set()), socks
    finally:
        ex.close()


@pytest.mark.timeout(2400)  # with the session's reference campaign if it runs first
def test_tiny_campaign_on_a_dask_cluster_survives_a_killed_worker(tmp_path, node_env,
                                                                 reference_tiny):
    env = {**node_env, 'LP_CAMPAIGN_DOMAIN_ID': node_env['ROS_DOMAIN_ID'],
           'LP_DOMAIN_LOCK_DIR': str(tmp_path / 'domains'),
           'DASK_LOGGING__DISTRIBUTED': 'warning', 'LP_RATES_FILE': str(tmp_path / 'r.json')}
    dask = str(Path(os.environ['VIRTUAL_ENV']) / 'bin' / 'dask')
    sched_file = tmp_path / 'scheduler.json'
    logs = tmp_path / 'cluster'
    logs.mkdir()
    procs: list[subprocess.Popen] = []

    def start(name, cmd):
        p = subprocess.Popen(cmd, env=env, stdout=open(logs / f'{name}.log', 'wb'),
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True)
        procs.append(p)
        return p

    sampled: dict[int, set[str]] = {}
    stop_sampling = threading.Event()
    try:
        # --dashboard-address: the HTTP server (health, metrics) runs with --no-dashboard too,
        # and binds to every interface unless told otherwise.
        start('scheduler', [dask, 'scheduler', '--host', '127.0.0.1', '--port', '0',
                            '--no-dashboard', '--dashboard-address', '127.0.0.1:0',
                            '--scheduler-file', str(sched_file)])
        end = time.monotonic() + 120
        while not sched_file.is_file():
            assert procs[0].poll() is None and time.monotonic() < end, \
                (logs / 'scheduler.log').read_text()
            time.sleep(0.2)
        time.sleep(0.5)
        address = json.loads(sched_file.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:'), address
        for k in (1, 2):
            start(f'worker{k}', [dask, 'worker', address, '--host', '127.0.0.1',
                                 '--nthreads', '1', '--nworkers', '1', '--no-dashboard',
                                 '--dashboard-address', '127.0.0.1:0', '--memory-limit', '0',
                                 '--name', f'w{k}'])

        def sample():  # the sockets of every process of the cluster, while it works
            while not stop_sampling.wait(1.0):
                for pid, addrs in _local_addresses(_tree(p.pid for p in procs)).items():
                    sampled.setdefault(pid, set()).update(addrs)
        threading.Thread(target=sample, daemon=True).start()

        folder = tmp_path / 'camp'
        for part in ('dataset', 'models'):
            shutil.copytree(reference_tiny.folder / part, folder / part)
        out = tmp_path / 'camp.out'
        t0 = time.monotonic()
        camp = subprocess.Popen([str(executable_path('latent_campaign', 'campaign')),
                                 '--profile', 'tiny', '--output', str(folder), '--scheduler',
                                 address, '--stages', *STAGES], env=env,
                                stdout=open(out, 'wb'), stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)

        # Kill the worker process (not its nanny) that runs a policy job, mid-run: a run has
        # written its first iteration and its trainer node is up under that worker.
        workers = {p.pid for p in procs[1:]}
        victim = key = None
        end = time.monotonic() + 900
        while victim is None:
            assert camp.poll() is None, out.read_text()[-3000:]
            assert time.monotonic() < end, 'no policy job ran'
            for pid in _tree(workers) - workers:
                # The job's nodes run under /<campaign>/policies_<run>_<seed>.
                run = re.search(r'/em_trainer .*__ns:=/\S+/policies_(\S+)_(\d+)(?: |$)',
                                _cmdline(pid))
                if run and (folder / 'policies' / run.group(1) / run.group(2) /
                            'log.jsonl').is_file():
                    stat = Path(f'/proc/{pid}/stat').read_text()
                    victim = int(stat.rsplit(')', 1)[1].split()[1])  # the worker process
                    key = f'{run.group(1)}/{run.group(2)}'
                    break
            time.sleep(0.1)
        os.kill(victim, signal.SIGKILL)
        t_kill = time.time()
        time.sleep(2.0)  # its nodes got SIGINT (PR_SET_PDEATHSIG) and shut down
        clean_fastdds_shm()
        assert camp.wait(900) == 0, out.read_text()[-4000:]
        wall = time.monotonic() - t0
        stop_sampling.set()
        text = out.read_text()
        assert 'Traceback' not in text, text[-3000:]
        assert 'executor: cluster tcp://127.0.0.1:' in text, text[:2000]

        # Complete: every stage done, every model, evaluation and run; bit for bit the numbers
        # of the session's uninterrupted reference campaign (the killed run resumed from its
        # checkpoint, not from scratch).
        stages = json.loads((folder / 'manifest.json').read_text())['stages']
        assert all(stages[s]['status'] == 'done' for s in STAGES), stages
        got = campaign_results(folder)
        assert got == reference_tiny.without('baseline')
        run_name, seed = key.rsplit('/', 1)
        bags = sorted(p.name for p in (folder / 'bags').iterdir())
        assert f'policies_{run_name}_{seed}_1' in bags, (key, bags)  # the retry's own bag

        # Replayable: every evaluation and every curve reproduces (the killed attempt's bag
        # may have lost its last split: 'incomplete' for that run, never a mismatch).
        rep = subprocess.run([str(executable_path('latent_campaign', 'replay_bags')),
                              str(folder), '--json', str(tmp_path / 'replay.json')], env=env,
                             capture_output=True, text=True, timeout=300)
        assert (tmp_path / 'replay.json').is_file(), rep.stdout[-2000:] + rep.stderr[-4000:]
        replay = json.loads((tmp_path / 'replay.json').read_text())
        assert len(replay['evaluations']) >= 6 and len(replay['curves']) == 6, replay
        assert all(r['status'] == 'ok' for r in replay['evaluations']), replay['evaluations']
        assert all(r['status'] == 'ok' or (r['status'] == 'incomplete' and r['run_id'] == key)
                   for r in replay['curves']), replay['curves']
        assert rep.returncode in (0, 1), rep.stdout + rep.stderr

        # Loopback only: every inet socket of the scheduler, nannies and workers.
        assert len(sampled) >= 5, sampled  # scheduler + 2 nannies + their worker processes
        foreign = {pid: bad for pid, a in sampled.items() if (bad := _off_loopback(a, set()))}
        assert not foreign, {p: (_cmdline(p)[:80], a) for p, a in foreign.items()}
        tcp = sorted({(t, port) for a in sampled.values() for t, ip, port in a
                      if t.startswith('tcp')})

        # No two graphs that ran at the same time on this host shared a domain id (the killed
        # attempt's graph counts until the kill).
        events = [json.loads(x) for x in (folder / 'logs' / 'domains.jsonl').read_text()
                  .splitlines()]
        spans, open_ = [], {}
        for e in events:
            if e['ev'] == 'domain':
                if e['job'] in open_:  # the killed attempt: no 'domain_free'
                    spans.append((*open_.pop(e['job']), t_kill))
                open_[e['job']] = (e['job'], e['domain_id'], e['t'])
            elif e['ev'] == 'domain_free':
                spans.append((*open_.pop(e['job']), e['t']))
        assert not open_, open_
        assert len(spans) >= 13, spans  # 6 evaluations, 6 runs and the retry, a showcase
        for i, (j1, d1, a1, b1) in enumerate(spans):
            for j2, d2, a2, b2 in spans[i + 1:]:
                assert not (d1 == d2 and a1 < b2 and a2 < b1), (j1, j2, d1)
        print(f'cluster campaign: {wall:.0f} s, killed {key} on pid {victim}; '
              f'{len(sampled)} cluster processes, {len(tcp)} TCP sockets all on loopback, '
              f'UDP {sorted({(ip, p) for a in sampled.values() for t, ip, p in a if "udp" in t})}'
              f', domains {sorted({d for _, d, _, _ in spans})}')
    finally:
        stop_sampling.set()
        for p in procs[::-1]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs[::-1]:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)
        clean_fastdds_shm()


def _unshare_works() -> bool:
    try:
        return subprocess.run(['unshare', '-m', '--propagation', 'private', 'true'],
                              capture_output=True, timeout=10).returncode == 0
    except (FileNotFoundError, subprocess.TimeoutExpired):
        return False


@pytest.mark.timeout(300)
@pytest.mark.skipif(not _unshare_works(), reason='needs unshare -m (a private mount namespace) '
                                                  'to give one worker another file system')
def test_a_campaign_folder_a_worker_cannot_see_is_refused(tmp_path):
    """Two real workers; one runs in a mount namespace where a tmpfs hides the campaign folder
    (as on a cluster node without the shared file system): the start-up check names it."""
    from latent_campaign.executor import Executor, SharedFolderError
    dask = str(Path(os.environ['VIRTUAL_ENV']) / 'bin' / 'dask')
    shared = tmp_path / 'shared'
    folder = shared / 'camp'
    folder.mkdir(parents=True)
    sched_file = tmp_path / 'scheduler.json'
    procs = []
    common = ['--host', '127.0.0.1', '--nthreads', '1', '--no-dashboard',
              '--dashboard-address', '127.0.0.1:0', '--memory-limit', '0']
    try:
        procs.append(subprocess.Popen(
            [dask, 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
             '--dashboard-address', '127.0.0.1:0', '--scheduler-file', str(sched_file)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        end = time.monotonic() + 120
        while not sched_file.is_file():
            assert procs[0].poll() is None and time.monotonic() < end
            time.sleep(0.2)
        time.sleep(0.5)
        address = json.loads(sched_file.read_text())['address']
        procs.append(subprocess.Popen([dask, 'worker', address, *common, '--name', 'sees'],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
        hide = (f'mount -t tmpfs none {shared} && exec {dask} worker {address} '
                f'{" ".join(common)} --name blind')
        procs.append(subprocess.Popen(['unshare', '-m', '--propagation', 'private', 'sh', '-c',
                                       hide], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True))
        ex = Executor(address, 2)
        try:
            end = time.monotonic() + 120
            while len(ex.client.scheduler_info(n_workers=-1)['workers']) < 2:
                assert time.monotonic() < end, 'the two workers never joined'
                time.sleep(0.2)
            with pytest.raises(SharedFolderError, match='not visible to the workers') as err:
                ex.check_shared_folder(folder, 'token-1')
            names = {w['name'] for w in ex.client.scheduler_info(n_workers=-1)['workers']
                     .values()}
            assert names == {'sees', 'blind'}
            blind = [a for a, w in ex.client.scheduler_info(n_workers=-1)['workers'].items()
                     if w['name'] == 'blind']
            sees = [a for a, w in ex.client.scheduler_info(n_workers=-1)['workers'].items()
                    if w['name'] == 'sees']
            assert blind[0] in str(err.value) and sees[0] not in str(err.value)
            assert not list(folder.glob('.shared-*'))  # the probe is removed again
        finally:
            ex.close()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)
