"""ROS_DOMAIN_IDs that no other graph on this host uses at the same time.

Every graph this project starts (a test's nodes, a campaign, a deployment) runs on a domain of
its own with LOCALHOST discovery.  A domain derived from a PID or a folder name alone can
collide with a concurrent graph (two pytest processes, a test beside a campaign): the two graphs
then discover each other and answer each other's requests.  ``claim_domain_id`` takes an
exclusive ``flock`` on ``<lock dir>/<id>.lock`` (``LP_DOMAIN_LOCK_DIR``, default
/tmp/lp-ros-domains) and keeps it until the claim is released (or every process holding the
descriptor ends: the kernel drops the lock), so concurrent claims on one host never share an
id.  Ids 1..100 (0 is everyone's default).
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path

# RTPS ports are 7400 + 250 * id + ...: up to id 100 they stay below Linux's ephemeral range
# (32768..), so no kernel-assigned socket can sit on a domain's port (ROS 2 advises 0..101).
FIRST_ID, LAST_ID = 1, 100
DEFAULT_LOCK_DIR = '/tmp/lp-ros-domains'  # docker/compose.yaml shares it between containers


def lock_dir() -> Path:
    """Where the locks live (``LP_DOMAIN_LOCK_DIR``, read at each claim)."""
    d = Path(os.environ.get('LP_DOMAIN_LOCK_DIR', DEFAULT_LOCK_DIR))
    d.mkdir(parents=True, exist_ok=True)
    return d


class DomainClaim:
    """One claimed domain id; ``release()`` (or process exit) frees it."""

    def __init__(self, domain_id: int, fd: int):
        self.domain_id = domain_id
        self._fd: int | None = fd

    @property
    def fd(self) -> int | None:
        """The locked descriptor: pass it to child processes (``pass_fds``) and the id stays
        claimed until they have exited too, even if this process is SIGKILLed first."""
        return self._fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> 'DomainClaim':
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __int__(self) -> int:
        return self.domain_id


def claim_domain_id(start: int | None = None) -> DomainClaim:
    """The first free id from ``start`` (default: derived from the PID), wrapping around.

    Raises RuntimeError when all of them are held.
    """
    folder = lock_dir()
    span = LAST_ID - FIRST_ID + 1
    first = (os.getpid() * 7 if start is None else start - FIRST_ID) % span
    for k in range(span):
        domain = FIRST_ID + (first + k) % span
        fd = os.open(folder / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f'{os.getpid()}\n'.encode())  # who holds it, for a reader of the folder
        return DomainClaim(domain, fd)
    raise RuntimeError(f'all ROS domain ids {FIRST_ID}..{LAST_ID} are claimed on this host '
                       f'(locks in {folder})')
