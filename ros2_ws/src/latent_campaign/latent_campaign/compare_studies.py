"""Two studies' findings side by side (issue 23: study v2 with v1's verdicts in a column).

    python -m latent_campaign.compare_studies results/study results/study-v2 [--output F.md]

Each study folder holds ``findings_power.csv`` (``reread_findings`` / the report) or, from
before the power columns, ``findings.csv``; rows are joined on the finding's ``key``.  The
table lists every finding of the newer study in its order (a finding only the older one has
comes last), with the paper's value, the older verdict, the newer measurement and verdict,
and the newer power where the finding has one; above it, the verdict counts of each.
"""
from __future__ import annotations

import argparse
from collections import Counter
import csv
from pathlib import Path
import sys
from typing import Sequence

from latent_campaign.findings import VERDICTS

FILES = ('findings_power.csv', 'findings.csv')
MISSING = '-'


def read_findings(folder: str | Path) -> list[dict[str, str]]:
    """The findings rows of a study folder (the first of FILES it has)."""
    for name in FILES:
        path = Path(folder) / name
        if path.is_file():
            with open(path, newline='') as f:
                return list(csv.DictReader(f))
    raise FileNotFoundError(f'{folder}: no {" or ".join(FILES)} (a study folder, e.g. '
                            'results/study, or a campaign folder after its report)')


def counts(rows: Sequence[dict[str, str]]) -> dict[str, int]:
    """Verdict -> number of findings, in VERDICTS order (verdicts not in it after)."""
    c = Counter(r['verdict'] for r in rows)
    return {v: c[v] for v in (*VERDICTS, *sorted(set(c) - set(VERDICTS))) if c[v]}


def _cell(text: str | None) -> str:
    return MISSING if not text else text.replace('|', '\\|').replace('\n', ' ')


def compare(old: Sequence[dict[str, str]], new: Sequence[dict[str, str]],
            old_name: str = 'v1', new_name: str = 'v2') -> str:
    """Markdown: the counts of both and one row per finding (joined on key)."""
    by_old = {r['key']: r for r in old}
    keys = [r['key'] for r in new] + [r['key'] for r in old
                                      if r['key'] not in {n['key'] for n in new}]
    by_new = {r['key']: r for r in new}

    def summary(name: str, rows: Sequence[dict[str, str]]) -> str:
        return f'{name}: ' + ', '.join(f'{n} {v}' for v, n in counts(rows).items())

    changed = sum(1 for k in keys if k in by_old and k in by_new
                  and by_old[k]['verdict'] != by_new[k]['verdict'])
    lines = [summary(old_name, old) + '.', '', summary(new_name, new) + '.', '',
             f'{changed} of {len(set(by_old) & set(by_new))} findings in both changed verdict.',
             '', f'| finding | paper | {old_name} verdict | {new_name} measured | '
             f'{new_name} verdict | {new_name} power if the paper were right |',
             '|---|---|---|---|---|---|']
    for k in keys:
        o, n = by_old.get(k, {}), by_new.get(k, {})
        ref = n or o
        lines.append('| ' + ' | '.join(_cell(x) for x in (
            ref.get('finding'), ref.get('paper'), o.get('verdict'), n.get('this_run'),
            n.get('verdict'), n.get('power_text'))) + ' |')
    return '\n'.join(lines) + '\n'


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='compare_studies', description=__doc__.split('\n')[0])
    ap.add_argument('old', help='the earlier study folder (e.g. results/study)')
    ap.add_argument('new', help='the later study folder (e.g. results/study-v2)')
    ap.add_argument('--names', nargs=2, default=('v1', 'v2'), metavar=('OLD', 'NEW'),
                    help='column names (default v1 v2)')
    ap.add_argument('--output', help='write the table here (default: standard output)')
    args = ap.parse_args(argv)
    try:
        text = compare(read_findings(args.old), read_findings(args.new), *args.names)
    except (FileNotFoundError, KeyError) as e:
        print(f'compare_studies: {e}', file=sys.stderr)
        return 2
    if args.output:
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
