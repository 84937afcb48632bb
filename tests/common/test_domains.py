"""Domain claims are exclusive across processes on one host and freed when released or when
the holder dies (latent_policy_common.domains)."""
from __future__ import annotations

import subprocess
import sys
import textwrap

from latent_policy_common import domains


def test_claims_are_exclusive_across_processes_and_freed_by_exit(tmp_path, monkeypatch):
    monkeypatch.setenv('LP_DOMAIN_LOCK_DIR', str(tmp_path))
    holder = subprocess.Popen([sys.executable, '-c', textwrap.dedent("""
        import sys
        from latent_policy_common import domains
        c = domains.claim_domain_id(57)
        print(c.domain_id, flush=True)
        sys.stdin.read()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == '57'
        mine = domains.claim_domain_id(57)
        assert mine.domain_id == 58  # 57 is held by the other process
        again = domains.claim_domain_id(58)
        assert again.domain_id == 59  # and a second claim here does not reuse 58
        mine.release()
        assert domains.claim_domain_id(58).domain_id == 58  # released: free again
    finally:
        holder.stdin.close()
        holder.wait(10)
    assert domains.claim_domain_id(57).domain_id == 57  # the holder exited: its lock is gone
    last = domains.LAST_ID
    assert domains.claim_domain_id(last).domain_id == last
    assert domains.claim_domain_id(last + 1).domain_id == domains.FIRST_ID  # wraps around
    # every id's RTPS ports lie below the kernel's ephemeral ports
    lo = int(open('/proc/sys/net/ipv4/ip_local_port_range').read().split()[0])
    assert 7400 + 250 * (last + 1) <= lo
