"""The campaign tests' shared reference: one uninterrupted tiny campaign per test session.

The project guarantees bit-identical results on one machine and library build (README
"Reproducibility"): a resumed, retried, cluster or interrupted campaign must give exactly the
numbers of an uninterrupted one made *here*, in the same session, with the same kernels.  Across
CPUs it guarantees no such thing (float32 training through oneDNN/MKL kernels whose summation
order depends on the ISA amplifies last-bit differences), so no test compares a campaign with
numbers recorded on another machine.
"""
from __future__ import annotations

from dataclasses import dataclass
import json
import os
from pathlib import Path
import subprocess
import time

import pytest

from latent_policy_commander.processes import executable_path
from latent_policy_common.dds import discovery_range
from lp_testing import built_once, campaign_results, claim_domain_for_test

# The reference's domain claim index: far from the function-scoped fixtures' counter.
_REFERENCE_CLAIM_INDEX = 50
# The stages whose numbers ``campaign_results`` keeps (not the faithful-EM runs, the analysis
# or the report: the tests check those in their own campaigns).
REFERENCE_STAGES = ('dataset', 'models', 'evaluation', 'policies', 'baseline')


@dataclass(frozen=True)
class Reference:
    """An uninterrupted tiny campaign: its folder, ``campaign_results`` and wall time."""

    folder: Path
    results: dict
    seconds: float

    def without(self, *names: str) -> dict:
        """The results less every key that names one of ``names`` (e.g. 'baseline')."""
        return {k: v for k, v in self.results.items() if not any(n in k for n in names)}


@pytest.fixture(scope='session')
def reference_tiny(tmp_path_factory) -> Reference:
    """``campaign --profile tiny --stages REFERENCE_STAGES`` run once, uninterrupted, on this
    machine in this session (once for all xdist workers: ``built_once``)."""

    def build(root: Path) -> float:
        claim = claim_domain_for_test(_REFERENCE_CLAIM_INDEX)
        try:
            folder = root / 'camp'
            env = dict(os.environ)
            env.update(ROS_DOMAIN_ID=str(claim.domain_id),
                       LP_CAMPAIGN_DOMAIN_ID=str(claim.domain_id),
                       ROS_AUTOMATIC_DISCOVERY_RANGE=discovery_range(), PYTHONUNBUFFERED='1',
                       LP_RATES_FILE=str(root / 'rates.json'))
            env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
            log = root / 'camp.out'
            t0 = time.monotonic()
            with open(log, 'wb') as out:
                rc = subprocess.run([str(executable_path('latent_campaign', 'campaign')),
                                     '--profile', 'tiny', '--output', str(folder),
                                     '--stages', *REFERENCE_STAGES], env=env,
                                    stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, timeout=1800).returncode
            assert rc == 0, log.read_text()[-4000:]
            stages = json.loads((folder / 'manifest.json').read_text())['stages']
            assert all(stages[s]['status'] == 'done' for s in REFERENCE_STAGES), stages
            return time.monotonic() - t0
        finally:
            claim.release()

    root, seconds = built_once(tmp_path_factory, 'reference', build)
    return Reference(root / 'camp', campaign_results(root / 'camp'), float(seconds))
