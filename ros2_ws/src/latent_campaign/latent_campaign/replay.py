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

import numpy as np

from latent_policy_common.bags import read_bag
from latent_policy_common.files import read_json, write_json


def curves_from_bag(path: Path) -> dict[str, dict[int, dict[int, float]]]:
    """run_id -> iteration -> episode index -> reward (duplicates from a re-run collapse)."""
    runs: dict[str, dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for m in read_bag(path):
        if m.msgtype.endswith('/Episode'):
            runs[m.msg.run_id][int(m.msg.iteration)][int(m.msg.index)] = float(m.msg.reward)
    return runs


def replay_campaign(folder: Path) -> dict:
    from evaluator.offline import replay_bag
    bags = sorted(p for p in (folder / 'bags').glob('*') if (p / 'metadata.yaml').is_file())
    out = {'evaluations': [], 'curves': []}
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
            online = read_json(online_path)
            same = (len(mean) == len(online['mean_rewards']) and
                    np.allclose(mean, online['mean_rewards'], rtol=0, atol=1e-12) and
                    counts == online['episodes'])
            row.update(online_mean_rewards=online['mean_rewards'],
                       max_abs_diff=float(np.max(np.abs(np.subtract(
                           mean, online['mean_rewards'])))) if len(mean) == len(
                           online['mean_rewards']) else None,
                       status='ok' if same else 'mismatch')
        out['curves'].append(row)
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
