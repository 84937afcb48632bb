"""The projection's reference rates from real campaigns: config/reference_rates.json.

    python scripts/calibrate_rates.py runs/tiny runs/quick \
        --output ros2_ws/src/latent_campaign/config/reference_rates.json --note '...'

Reads each campaign folder's manifest (its profile) and the timeline record of its last run
(logs/jobs.jsonl, latent_campaign.timeline), measures every rate of latent_campaign.schedule
(a key measured in several campaigns: their seconds over their units, so the larger campaign
weighs more), and writes them with this machine's description (cores, CPU model, torch's CPU
capability; run it on the machine the campaigns ran on) and the campaigns' stage times.
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path
import sys

from latent_campaign.profiles import PROFILES, profile_from_manifest
from latent_campaign.progress import this_machine
from latent_campaign.schedule import evaluation_work
from latent_campaign.timeline import job_rows, load_records, measured_rates, utilisation


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('campaigns', nargs='+', type=Path)
    ap.add_argument('--output', type=Path, required=True)
    ap.add_argument('--note', default='', help='how the machine was used while they ran')
    ap.add_argument('--per-core', action='store_true',
                    help='rates as if each worker had a core of its own (each job scaled by '
                         'its CPU seconds over its wall seconds): campaigns run while other '
                         'work shared the cores')
    args = ap.parse_args(argv)
    sums: dict[str, list[float]] = {}
    sources = []
    # a campaign recorded without CPU seconds counts at the others' mean utilisation
    uses = [u for f in args.campaigns if (u := utilisation(job_rows(load_records(
        f / 'logs' / 'jobs.jsonl')))) is not None]
    default_use = sum(uses) / len(uses) if uses else None
    for folder in args.campaigns:
        manifest = json.loads((folder / 'manifest.json').read_text())
        profile = profile_from_manifest(manifest['config'])  # as that campaign ran
        recs = load_records(folder / 'logs' / 'jobs.jsonl')
        if not recs:
            print(f'{folder}: no timeline record (logs/jobs.jsonl)', file=sys.stderr)
            return 1
        for key, (sec, units) in measured_rates(recs, profile, args.per_core, default_use).items():
            s = sums.setdefault(key, [0.0, 0.0])
            s[0] += sec
            s[1] += units
        loads = [r['load'] for r in recs if 'load' in r]
        use = utilisation(job_rows(recs))
        sources.append({'folder': str(folder), 'profile': profile.name,
                        'created': manifest.get('created'),
                        'load_average': round(sum(loads) / len(loads), 2) if loads else None,
                        'cpu_per_wall': round(use, 3) if use is not None else
                        f'not recorded (taken as {default_use:.3f})' if default_use else None,
                        'stage_seconds': {s: e.get('seconds') for s, e in
                                          manifest['stages'].items()}})
    # Evaluation of a profile not measured: a line through the measured profiles' seconds
    # against their evaluation size (latent_campaign.schedule.evaluation_work).
    evals = sorted((evaluation_work(PROFILES[k.split('/', 1)[1]]), s / u)
                   for k, (s, u) in sums.items() if k.startswith('evaluate/'))
    if len(evals) >= 2:
        (w1, e1), (w2, e2) = evals[0], evals[-1]
        unit = max(0.0, (e2 - e1) / (w2 - w1)) if w2 > w1 else 0.0
        sums['evaluation_unit'] = [unit, 1.0]
        sums['evaluation_fixed'] = [max(0.0, e1 - unit * w1), 1.0]
    # A profile not measured: its analysis and report take the longest measured.
    for stage in ('analysis', 'report'):
        got = [s / u for k, (s, u) in sums.items() if k.startswith(f'{stage}/')]
        if got:
            sums[f'{stage}/any'] = [max(got), 1.0]
    out = {'machine': {**this_machine(), 'note': args.note},
           'measured': dt.date.today().isoformat(),
           'how': 'scripts/calibrate_rates.py from the timeline records of these campaigns '
                  '(2 workers); keys: latent_campaign.schedule'
                  + ('; per core: each job scaled by its CPU seconds over its wall seconds'
                     if args.per_core else ''),
           'campaigns': sources,
           'rates': {k: round(s / u, 6) for k, (s, u) in sorted(sums.items())}}
    args.output.write_text(json.dumps(out, indent=1) + '\n')
    print(f'{args.output}: {len(out["rates"])} rates from {len(sources)} campaigns')
    return 0


if __name__ == '__main__':
    sys.exit(main())
