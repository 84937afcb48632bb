"""replay_bags: recompute a campaign's evaluation measures and learning curves from its bags
alone (rosbags, no ROS graph) and check them against the online results.

    replay_bags runs/quick                 # every bag of the campaign
    replay_bags runs/quick --json out.json

- evaluation bags (``evaluation_samples`` + ``metrics``): every measure is recomputed from the
  recorded samples (evaluator.offline) and must equal the online result exactly;
- policy bags (``episodes``): each run's learning curve (mean reward per iteration, cumulative
  episodes) is rebuilt from its Episode messages and compared with ``policies/*/*/run.json``
  (tolerance 1e-12; an iteration re-run after a crash is published twice and counted once).
Exit status 0 when everything matches.
"""
from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path
import sys
from typing import Any

import numpy as np

from evaluator.offline import replay_bag
from latent_policy_common.bags import read_bag
from latent_policy_common.files import read_json, write_json


def curves_from_bag(path: Path) -> dict[str, dict[int, dict[int, float]]]:
    """run_id -> iteration -> episode index -> reward (duplicates from a re-run collapse)."""
    runs: dict[str, dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for m in read_bag(path):
        if m.msgtype.endswith('/Episode'):
            ep: Any = m.msg  # decoded from the bag's own definition of Episode
            runs[ep.run_id][int(ep.iteration)][int(ep.index)] = float(ep.reward)
    return runs


def replay_campaign(folder: Path) -> dict:
    bags = sorted(p for p in (folder / 'bags').glob('*') if (p / 'metadata.yaml').is_file())
    out: dict[str, list] = {'evaluations': [], 'curves': []}
    curves: dict[str, dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for bag in bags:
        if bag.name.startswith('evaluation'):
            for row in replay_bag(bag):
                row['bag'] = bag.name
                out['evaluations'].append(row)
        else:
            for run_id, iters in curves_from_bag(bag).items():
                for it, eps in iters.items():
                    curves[run_id][it].update(eps)
    for run_id, iters in sorted(curves.items()):
        model_id, seed = run_id.rsplit('/', 1)
        online_path = folder / 'policies' / model_id / seed / 'run.json'
        row = {'run_id': run_id, 'iterations_in_bag': len(iters)}
        mean = [float(np.mean(list(iters[i].values()))) for i in sorted(iters)]
        counts = np.cumsum([len(iters[i]) for i in sorted(iters)]).tolist()
        row.update(offline_mean_rewards=mean, offline_episodes=counts)
        if not online_path.is_file():
            row.update(status='incomplete', reason='no run.json (the run did not finish)')
        else:
            row.update(compare_curve(iters, read_json(online_path)))
        out['curves'].append(row)
    return out


def compare_curve(iters: dict[int, dict[int, float]], online: dict) -> dict:
    """Compare a run's recorded episodes with its online learning curve, iteration by iteration.

    An iteration is checked when the bags hold all of its episodes; iterations that are absent
    or partial (a killed recorder loses its last, unclosed split) make the curve 'incomplete',
    never a false 'mismatch'.  Any complete iteration whose mean reward differs is a mismatch.
    """
    online_mean = online['mean_rewards']
    sizes = np.diff([0] + list(online['episodes'])).tolist()
    checked, missing, diffs = [], [], []
    for i, (want, size) in enumerate(zip(online_mean, sizes)):
        eps = iters.get(i, {})
        if len(eps) != size:
            missing.append(i)
            continue
        checked.append(i)
        diffs.append(abs(float(np.mean(list(eps.values()))) - want))
    worst = max(diffs, default=0.0)
    status = ('mismatch' if worst > 1e-12 else 'incomplete' if missing else 'ok')
    out = {'online_mean_rewards': online_mean, 'iterations_checked': len(checked),
           'max_abs_diff': worst, 'status': status}
    if missing:
        out['reason'] = (f'iterations {missing} are not (fully) in the bags: lost with a killed '
                         "recorder's last split; the others match" if status != 'mismatch'
                         else f'iterations {missing} missing')
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('campaign', help='campaign folder (with bags/, metrics/, policies/)')
    ap.add_argument('--json', help='write the comparison here (default: '
                                   '<campaign>/report/replay.json)')
    args = ap.parse_args(argv)
    folder = Path(args.campaign)
    if not (folder / 'bags').is_dir():
        print(f'replay_bags: {folder} has no bags/ folder', file=sys.stderr)
        return 2
    res = replay_campaign(folder)
    for r in res['evaluations']:
        extra = r.get('reason') or ' '.join(f'{k}={v:.6g}' for k, v in r['offline'].items()
                                            if v is not None)
        print(f"evaluation {r['model_id']:>8} [{r['bag']}]  {r['status']:10} {extra}")
    for r in res['curves']:
        last = r['offline_mean_rewards'][-1] if r['offline_mean_rewards'] else float('nan')
        print(f"curve      {r['run_id']:>12}  {r['status']:10} {r['iterations_in_bag']} "
              f"iterations, final mean reward {last:.4f}")
    write_json(args.json or folder / 'report' / 'replay.json', res)
    rows = res['evaluations'] + res['curves']
    if not rows:
        print('replay_bags: no evaluation samples or episodes in the bags', file=sys.stderr)
        return 1
    bad = [r for r in rows if r['status'] == 'mismatch']
    print(f'replay_bags: {len(rows) - len(bad)} of {len(rows)} reproduced '
          f'({sum(r["status"] == "incomplete" for r in rows)} incomplete)')
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
