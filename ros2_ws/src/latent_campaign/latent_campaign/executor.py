"""Where the campaign's jobs run: a Dask distributed client, one code path for both cases.

- ``Executor(None, jobs)``: an embedded ``LocalCluster(host='127.0.0.1', n_workers=jobs,
  threads_per_worker=1, processes=True, dashboard_address=None)``: the scheduler, the nannies
  and the workers listen on loopback only, and the workers are child processes of the campaign
  (they exit with it).
- ``Executor('tcp://HOST:PORT', ...)``: a running cluster (``dask scheduler`` / ``dask worker``,
  dask-jobqueue, Kubernetes).  Its workers must see the campaign folder at the same path
  (:meth:`Executor.check_shared_folder`).

Jobs that train a model ask for ``resources={'GPU': 1}`` when the campaign's device is cuda (the
embedded cluster then gives each worker one 'GPU'); a job that raises is run again ``retries``
times; a job whose worker dies is rescheduled by the scheduler (``allowed-failures``) and, like a
retry, resumes from its own checkpoint in the campaign folder.
"""
from __future__ import annotations

import logging
from multiprocessing import resource_tracker
import os
from pathlib import Path
import signal
import time

from latent_campaign.jobs import shared_folder_probe

LOOPBACK = '127.0.0.1'


def _quiet() -> None:
    """Dask's own log lines (worker start/stop, a lost worker) stay out of the campaign's
    output; workers started from here inherit it through the environment."""
    os.environ.setdefault('DASK_LOGGING__DISTRIBUTED', 'error')
    for name in ('distributed', 'tornado', 'asyncio'):
        logging.getLogger(name).setLevel(logging.CRITICAL)


class SharedFolderError(RuntimeError):
    pass


class Executor:
    def __init__(self, scheduler: str | None, jobs: int, gpu: bool = False, retries: int = 2):
        _quiet()
        # deferred: dask reads DASK_LOGGING__DISTRIBUTED when distributed is first imported,
        # so _quiet() must run first (and the import costs ~1.2-1.6 s after importing
        # latent_campaign.campaign, python -c, medians of 5 runs under load).
        from distributed import Client, LocalCluster
        self.gpu, self.retries, self.cluster = gpu, retries, None
        if scheduler:
            self.client = Client(scheduler, timeout='30s')
        else:
            # The workers are started with SIGINT ignored (inherited through exec): a terminal's
            # Ctrl-C reaches the whole process group, and the campaign stops its jobs itself
            # (the stop file, then closing the cluster); their own children get the default
            # back (processes.start_child).  A Ctrl-C within the second the start takes is
            # not seen.
            before = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                self.cluster = LocalCluster(host=LOOPBACK, n_workers=max(1, jobs),
                                            threads_per_worker=1, processes=True,
                                            dashboard_address=None, memory_limit=0,
                                            resources={'GPU': 1} if gpu else None)
            finally:
                signal.signal(signal.SIGINT, before)
            self.client = Client(self.cluster)
        self.scheduler = self.client.scheduler.address

    def describe(self) -> str:
        workers = self.client.scheduler_info(n_workers=-1)['workers']
        kind = 'embedded LocalCluster' if self.cluster is not None else 'cluster'
        return f'{kind} {self.scheduler}, {len(workers)} workers'

    def submit(self, fn, *args, key: str, priority: int = 0, gpu: bool = False):
        return self.client.submit(fn, *args, key=key, priority=priority, retries=self.retries,
                                  pure=False,
                                  resources={'GPU': 1} if gpu and self.gpu else None)

    def subscribe(self, topic: str, handler) -> None:
        self.client.subscribe_topic(topic, handler)

    def check_shared_folder(self, folder: Path, token: str) -> None:
        """A token written here must be read back by a job on every worker: the campaign
        folder is the state every job shares."""
        probe = folder / f'.shared-{token}'
        probe.write_text(token)
        try:
            end = time.monotonic() + 60.0
            while not self.client.scheduler_info(n_workers=-1)['workers']:
                if time.monotonic() > end:
                    raise SharedFolderError(f'no workers joined {self.scheduler} within 60 s')
                time.sleep(0.2)
            seen = self.client.run(shared_folder_probe, str(probe), token)
        finally:
            probe.unlink(missing_ok=True)
        blind = sorted(w for w, got in seen.items() if got != token)
        if blind:
            raise SharedFolderError(
                f'the campaign folder {folder} is not visible to the workers {blind} at the same '
                f'path: put it on a file system every worker mounts there (NFS, a shared '
                f'volume) or run the campaign with the embedded cluster')

    def drain(self, futures, timeout: float) -> None:
        """Cancel what has not started; give the running jobs ``timeout`` s to stop."""
        from distributed import wait  # deferred: after _quiet(), as in Executor.__init__
        running = self.client.processing()
        keys = {k for ks in running.values() for k in ks}
        idle = [f for f in futures if not f.done() and f.key not in keys]
        if idle:
            self.client.cancel(idle)
        busy = [f for f in futures if not f.done()]
        if busy:
            try:
                wait(busy, timeout=timeout)
            except Exception:  # noqa: BLE001 - a TimeoutError: closing kills the rest
                pass

    def close(self) -> None:
        try:
            self.client.close(timeout=20)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=20)
                _reap_children(15.0)


def _reap_children(timeout: float) -> None:
    """After the embedded cluster: the multiprocessing resource tracker it started is stopped
    and every child process has exited (a campaign leaves no process behind)."""
    try:
        # the stdlib's own clean-up (private, so not in its type stubs)
        resource_tracker._resource_tracker._stop()  # type: ignore[attr-defined]  # noqa: SLF001
    except Exception:  # noqa: BLE001 - not started, or another Python
        pass
    end = time.monotonic() + timeout
    me = os.getpid()
    while time.monotonic() < end:
        kids = []
        for task in Path(f'/proc/{me}/task').iterdir():
            try:
                kids += (task / 'children').read_text().split()
            except OSError:
                pass
        live = [k for k in kids if _state(int(k)) not in ('Z', '')]
        if not live:
            return
        time.sleep(0.1)


def _state(pid: int) -> str:
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        return ''
