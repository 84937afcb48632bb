"""compare_studies: two studies' findings joined on their key, verdict counts of each."""
from __future__ import annotations

import csv
from pathlib import Path

from latent_campaign.compare_studies import compare, main, read_findings

ROOT = Path(__file__).resolve().parents[2]
FIELDS = ('key', 'finding', 'paper', 'this_run', 'verdict', 'power_text')


def _write(folder: Path, rows, name='findings_power.csv'):
    folder.mkdir()
    with open(folder / name, 'w', newline='') as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        for key, verdict, run in rows:
            w.writerow({'key': key, 'finding': f'finding {key}', 'paper': f'paper {key}',
                        'this_run': run, 'verdict': verdict, 'power_text': f'power {key}'})


def test_rows_join_on_key_and_counts_are_per_study(tmp_path):
    _write(tmp_path / 'v1', [('a', 'agrees', 'R = 1'), ('b', 'disagrees', 'R = 2'),
                             ('gone', 'agrees', 'R = 3')], name='findings.csv')
    _write(tmp_path / 'v2', [('b', 'agrees', 'R = +0.9 | p 0.01'), ('a', 'agrees', 'R = 5'),
                             ('new', 'same sign but not significant', 'R = 6')])
    text = compare(read_findings(tmp_path / 'v1'), read_findings(tmp_path / 'v2'))
    assert 'v1: 2 agrees, 1 disagrees.' in text
    assert 'v2: 2 agrees, 1 same sign but not significant.' in text
    assert '1 of 2 findings in both changed verdict.' in text
    rows = [line for line in text.splitlines() if line.startswith('| finding ')][1:]  # no header
    assert [r.split(' | ')[0] for r in rows] == ['| finding b', '| finding a', '| finding new',
                                                 '| finding gone']
    assert rows[0] == ('| finding b | paper b | disagrees | R = +0.9 \\| p 0.01 | agrees | '
                       'power b |')
    assert rows[2].split(' | ')[2] == '-' and rows[3].split(' | ')[3:5] == ['-', '-']


def test_committed_study_against_itself_changes_nothing(tmp_path, capsys):
    assert main([str(ROOT / 'results/study'), str(ROOT / 'results/study')]) == 0
    out = capsys.readouterr().out
    assert '0 of 19 findings in both changed verdict.' in out
    assert out.count('\n| ') == 20  # the header and 19 findings


def test_a_folder_without_findings_is_refused(tmp_path, capsys):
    assert main([str(tmp_path), str(ROOT / 'results/study')]) == 2
    assert 'no findings_power.csv or findings.csv' in capsys.readouterr().err
