"""replay_evaluation: recompute every measure from a bag of evaluations (no ROS needed).

The bag must hold the ``evaluation_samples`` and ``metrics`` topics the evaluator node
publishes.  For each evaluation in it, the samples are turned back into SampleRecords, the
settings are read from the online result carried by the ModelMetrics message, the measures are
recomputed with ``recompute_from_samples``, and the numbers are compared with the online ones.

    replay_evaluation BAG [--json OUT] [--model ID]
Exit status 0 when every evaluation reproduces its online numbers exactly, 1 otherwise.
"""
from __future__ import annotations

import argparse
from collections import defaultdict
import json
import sys

from evaluator import metrics as M
from evaluator.ros_conversions import msg_to_record
from latent_policy_common.bags import read_bag
from latent_policy_common.files import write_json


def replay_bag(path, model: str | None = None) -> list[dict]:
    """Recompute every complete evaluation of a bag; one dict per evaluation."""
    records = defaultdict(list)
    online = {}
    for m in read_bag(path):
        msgtype = m.msgtype.rsplit('/', 1)[-1]
        if msgtype == 'EvaluationSamples':
            records[(m.msg.model_id, m.msg.evaluation_id)].append(msg_to_record(m.msg))
        elif msgtype == 'ModelMetrics':
            d = json.loads(m.msg.result_json)
            online[(m.msg.model_id, d['metadata'].get('evaluation_id'))] = d
    out = []
    for key, recs in sorted(records.items()):
        if model and key[0] != model:
            continue
        entry = {'model_id': key[0], 'evaluation_id': key[1], 'records': len(recs)}
        if key not in online:
            entry.update(status='incomplete', reason='no ModelMetrics for this evaluation '
                         '(the evaluation did not finish before the bag ended)')
            out.append(entry)
            continue
        ref = M.EvaluationResult.from_dict(online[key])
        try:
            res = M.recompute_from_samples(recs, ref.settings)
        except ValueError as e:  # e.g. a record the recorder never took
            entry.update(status='incomplete', reason=f'the bag lacks samples: {e}')
            out.append(entry)
            continue
        entry.update(online=ref.summary(), offline=res.summary(),
                     identical=bool(res.same_numbers(ref)),
                     status='ok' if res.same_numbers(ref) else 'mismatch')
        out.append(entry)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('bag', help='rosbag2 folder (MCAP) with evaluation_samples and metrics')
    ap.add_argument('--model', help='only this model id')
    ap.add_argument('--json', help='write the comparison to this JSON file')
    args = ap.parse_args(argv)
    try:
        rows = replay_bag(args.bag, args.model)
    except (FileNotFoundError, ValueError) as e:
        print(f'replay_evaluation: {e}', file=sys.stderr)
        return 2
    if not rows:
        print(f'replay_evaluation: no evaluation samples in {args.bag}', file=sys.stderr)
        return 1
    for r in rows:
        if r['status'] == 'incomplete':
            print(f"{r['model_id']:>8}  incomplete: {r['reason']}")
            continue
        nums = ' '.join(f'{k}={v:.6g}' for k, v in r['offline'].items() if v is not None)
        print(f"{r['model_id']:>8}  {r['status']:8}  {nums}")
    if args.json:
        write_json(args.json, rows)
    return 0 if all(r['status'] == 'ok' for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
