"""The campaign under a user's hands: one SIGINT (a terminal's Ctrl-C, sent to the campaign's
process group) or one SIGTERM (``kill``, ``docker stop``) during the models stage and again
during the policies stage of the tiny profile stops everything it started within a bound, with
exit code 130, no traceback and no surviving process (checked by the PIDs collected from /proc
before the signal); the manifest marks the stage 'interrupted'; the rerun completes with the
results of the session's uninterrupted reference campaign, bit for bit (same machine and build;
SIGTERM: the first stop only, the rest is the same path); the progress lines show epoch and
iteration counts moving.
The campaign starts from the reference's data set and all but two of its trained models (a
resumed campaign finds them done), so the first signal meets those two trainings; it runs every
stage but faithful_em (policy jobs of the same kind as the policies stage's, after a SIGKILL
resumed by test_campaign.py; campaign_results does not compare them): suite time (docs/testing.md).
A trainer CLI stopped by SIGINT resumes from its last checkpoint without repeating epochs."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import time

import pytest

from latent_policy_commander.processes import executable_path
from latent_policy_common.dds import discovery_range
from lp_testing import campaign_results

pytestmark = pytest.mark.slow

# The models the campaign trains (the reference's other models are copied in).
TRAINED_HERE = ('VAE9', 'GAN9')
STAGES = ('dataset', 'models', 'evaluation', 'policies', 'baseline', 'analysis', 'report')
STOP_BOUND_S = 60.0  # grace 5 s, the nodes' shutdown; 33 s measured at load 14, nice 19


# --- processes, from /proc ---------------------------------------------------------------------
def _stat(pid: int) -> tuple[int, str, int] | None:
    """(ppid, state, start time) of a live process, None when it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(')') + 2:].split()
    return int(fields[1]), fields[0], int(fields[19])


def _descendants(root: int) -> dict[int, int]:
    """pid -> start time of every live descendant of ``root``."""
    children: dict[int, list[int]] = {}
    starts: dict[int, int] = {}
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None:
            children.setdefault(st[0], []).append(int(entry.name))
            starts[int(entry.name)] = st[2]
    out, todo = {}, [root]
    while todo:
        for c in children.get(todo.pop(), []):
            out[c] = starts[c]
            todo.append(c)
    return out


def _survivors(pids: dict[int, int]) -> list[int]:
    """The processes of ``pids`` that still run (same PID and start time, not a zombie)."""
    return [p for p, start in pids.items()
            if (st := _stat(p)) is not None and st[2] == start and st[1] != 'Z']


def _sigint_default() -> None:
    """A test run from a background job may inherit an ignored SIGINT; a terminal's is not."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# --- the campaign as a user runs it -------------------------------------------------------------
class Campaign:
    def __init__(self, folder: Path, env: dict, stages=None):
        self.folder, self.env = folder, env
        self.out = folder.parent / f'{folder.name}.out'
        self.stages = list(stages or [])

    def start(self) -> subprocess.Popen:
        self.mark = self.out.stat().st_size if self.out.exists() else 0
        cmd = [str(executable_path('latent_campaign', 'campaign')), '--profile', 'tiny',
               '--output', str(self.folder)] + (['--stages', *self.stages] if self.stages
                                                 else [])
        # A session of its own, as a shell's foreground job: killpg reaches what a terminal's
        # Ctrl-C reaches.
        self.proc = subprocess.Popen(cmd, env=self.env, stdout=open(self.out, 'ab'),
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, preexec_fn=_sigint_default)
        return self.proc

    def output(self) -> str:
        return self.out.read_bytes()[self.mark:].decode(errors='replace')

    def wait_for(self, pattern: str, timeout: float = 1200.0) -> re.Match:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if m := re.search(pattern, self.output()):
                return m
            assert self.proc.poll() is None, f'exited {self.proc.returncode}:\n' \
                                             f'{self.output()[-3000:]}'
            time.sleep(0.2)
        raise AssertionError(f'no {pattern!r} within {timeout} s:\n{self.output()[-3000:]}')

    def finish(self, timeout: float = 1800.0) -> int:
        rc = self.proc.wait(timeout)
        assert rc == 0, self.output()[-4000:]
        return rc

    def stages_status(self) -> dict:
        return json.loads((self.folder / 'manifest.json').read_text())['stages']

    def interrupt(self, sig: int, stage: str) -> dict:
        """``sig`` as a user sends it; checks the clean stop and returns the stage entry."""
        pids = _descendants(self.proc.pid)
        assert len(pids) >= 2, pids  # trainings, or the nodes of the graph
        t0 = time.monotonic()
        if sig == signal.SIGINT:
            os.killpg(self.proc.pid, signal.SIGINT)  # Ctrl-C: the foreground process group
        else:
            self.proc.send_signal(sig)  # kill -TERM <pid>
        rc = self.proc.wait(STOP_BOUND_S + 30)
        took = time.monotonic() - t0
        out = self.output()
        assert rc == 130, out[-3000:]
        assert took < STOP_BOUND_S, f'{took:.1f} s to stop'
        assert _survivors(pids) == [], {p: _stat(p) for p in _survivors(pids)}
        assert 'Traceback' not in out, out[-3000:]
        resume = [ln for ln in out.splitlines() if 'Resume with: campaign --profile tiny' in ln]
        # Jobs of a later stage may run already (an evaluation whose model is trained): the
        # line names every stage that was running ('during evaluation and policies (...)').
        assert len(resume) == 1, out[-2000:]
        during = re.search(r'during ([a-z_ ]+?)(?: \(|;)', resume[0])
        assert during and stage in during.group(1).split(' and '), resume[0]
        entry = self.stages_status()[stage]
        assert entry['status'] == 'interrupted', entry
        assert entry['signal'] == signal.Signals(sig).name
        return entry


def _moving(out: str, stage: str, unit: str) -> dict[str, list[int]]:
    counts: dict[str, list[int]] = {}
    for key, n in re.findall(rf'\[progress\] {stage}: (\S+) {unit} (\d+)/\d+', out):
        counts.setdefault(key, []).append(int(n))
    return counts


def _env(domain_id: int, tmp: Path) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), LP_CAMPAIGN_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE=discovery_range(), PYTHONUNBUFFERED='1',
               LP_RATES_FILE=str(tmp / 'rates.json'))
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    return env


def _policy_run_midway_after_models(run: Campaign, timeout: float = 1200.0) -> str:
    """The key of a policy run whose iteration line (not its last) was printed after the
    manifest marked the models stage done, and that has no result yet."""
    end = time.monotonic() + timeout
    while run.stages_status().get('models', {}).get('status') != 'done':
        assert run.proc.poll() is None, run.output()[-3000:]
        assert time.monotonic() < end, 'the models stage never finished'
        time.sleep(0.1)
    mark = len(run.output())
    while True:
        for key, n, total in re.findall(r'\[progress\] policies: (\S+) iteration (\d+)/(\d+) '
                                        r'episodes', run.output()[mark:]):
            name, seed = key.rsplit('/', 1)
            if int(n) < int(total) and not (run.folder / 'policies' / name / seed /
                                            'run.json').exists():
                return key
        assert run.proc.poll() is None, run.output()[-3000:]
        assert time.monotonic() < end, f'no policy run mid-way:\n{run.output()[-3000:]}'
        time.sleep(0.1)


@pytest.mark.timeout(3600)  # ~90 s a campaign when idle; a loaded 2-core machine: 10x
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_one_signal_stops_everything_and_the_rerun_completes(sig, tmp_path, ros_domain_id,
                                                             reference_tiny):
    folder = tmp_path / 'sigcamp'  # its own ROS namespace
    shutil.copytree(reference_tiny.folder / 'dataset', folder / 'dataset')
    shutil.copytree(reference_tiny.folder / 'models', folder / 'models',
                    ignore=lambda d, names: TRAINED_HERE if Path(d).name == 'models' else ())
    run = Campaign(folder, _env(ros_domain_id, tmp_path), stages=STAGES)
    run.start()
    run.wait_for(r'\[campaign\] tiny profile on this machine \(CPU\): about .*')
    assert '[campaign]   rates from ' in run.output()

    # 1. In the models stage, while trainings run (an epoch line has been shown).
    run.wait_for(r'\[progress\] models: \S+ epoch [1-9]\d*/\d+ loss')
    entry = run.interrupt(sig, 'models')
    assert entry['interrupted_items'] and set(entry['interrupted_items']) <= set(
        TRAINED_HERE), entry
    assert run.stages_status()['dataset']['status'] == 'done'
    if sig == signal.SIGTERM:
        return  # the same stop path as SIGINT from here on (one Stopper): not run twice

    # 2. The rerun resumes there; stopped again in the policies stage, mid-run, once the
    # models stage is done (policy jobs start as their own model exists, so a policy
    # iteration alone does not mean every model is trained): the state waited for is the
    # manifest's, and the run stopped is one whose iteration line came after it.
    run.start()
    run.wait_for(r'\[campaign\] dataset: done already')
    key = _policy_run_midway_after_models(run)
    entry = run.interrupt(sig, 'policies')
    assert key in entry['interrupted_items'], entry  # with the run on the other worker
    stopped = set(entry['interrupted_items'])
    assert run.stages_status()['models']['status'] == 'done'

    # 3. The rerun completes; the interrupted policy run resumes from its checkpoint: its
    # first progress line is past iteration 1.
    run.start()
    run.finish()
    assert {s: run.stages_status()[s]['status'] for s in STAGES} == dict.fromkeys(STAGES, 'done')
    resumed = _moving(run.output(), 'policies', 'iteration')
    assert key not in resumed or resumed[key][0] >= 2, resumed
    # bit for bit the numbers of the uninterrupted reference campaign made in this session
    assert campaign_results(folder) == reference_tiny.results
    replay = json.loads((folder / 'report' / 'replay.json').read_text())
    assert {r['status'] for r in replay['evaluations']} == {'ok'}, replay
    for r in replay['curves']:
        # The runs the signal stopped (``key`` and, often, the policy run on the other worker)
        # may have lost episodes of their stopped attempt with the recorder (under load its
        # SIGINT can come before the last split is written); every iteration that is in the
        # bags must still match (``key`` had one), every other run be complete.
        if r['run_id'] in stopped and r['status'] == 'incomplete':
            assert r['iterations_checked'] >= (r['run_id'] == key), r
            assert r['max_abs_diff'] == 0.0, r
        else:
            assert r['status'] == 'ok', r

    # Progress: epoch and iteration counts move; ETAs and the projection were shown.
    text = run.out.read_text()
    epochs = _moving(text, 'models', 'epoch')
    assert any(len(set(v)) >= 2 for v in epochs.values()), epochs
    iterations = _moving(text, 'policies', 'iteration')
    assert any(len(set(v)) >= 2 for v in iterations.values()), iterations
    assert re.search(r'ETA stage \d+ (s|min), campaign \d+', text), text[-2000:]


def test_trainer_cli_stopped_by_sigint_resumes_from_its_last_checkpoint(demo_dataset,
                                                                          tmp_path):
    from generative_models.training import load_checkpoint
    # The SIGINT comes once 3 epochs are logged; the rerun trains the rest.  (A child that
    # inherited an ignored SIGINT from a background job ran to the end: preexec_fn restores
    # the default, which is what a terminal's Ctrl-C meets.)
    EPOCHS = 20  # noqa: N806
    models = tmp_path / 'models'
    cmd = [str(executable_path('generative_models', 'train_generative_model')), '--dataset',
           str(demo_dataset), '--model', 'VAE1', '--output', str(models), '--profile', 'quick',
           '--epochs', str(EPOCHS), '--checkpoint-every', '2', '--threads', '1',
           '--no-progress']
    log_csv = models / 'VAE1' / 'training_log.csv'
    env = {k: v for k, v in os.environ.items() if k != '_ROS_WHEELS_BOOTSTRAP_COMPLETE'}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True, preexec_fn=_sigint_default)
    end = time.monotonic() + 900  # a loaded machine starts torch slowly
    while not (log_csv.is_file() and len(log_csv.read_text().splitlines()) >= 4):  # 3 epochs
        assert proc.poll() is None and time.monotonic() < end, proc.stderr.read()[-2000:]
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(120) != 0
    proc.stderr.close()
    before = list(csv.DictReader(open(log_csv)))
    done = load_checkpoint(models / 'VAE1' / 'checkpoint.pt')['epoch']
    assert done % 2 == 0 and 2 <= done < EPOCHS and len(before) >= done
    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f'resuming at epoch {done} of {EPOCHS}' in rerun.stderr
    after = list(csv.DictReader(open(log_csv)))
    assert [int(r['epoch']) for r in after] == list(range(1, EPOCHS + 1))
    assert after[:done] == before[:done]  # finished epochs are kept, not trained again
