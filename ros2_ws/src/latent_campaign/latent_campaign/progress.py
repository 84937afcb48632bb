"""Progress a person can read inside the campaign's long stages, and ETAs from measured rates.

The display: the campaign bar, the stage bar under it and one line per running job (its epoch
or EM iteration and its loss or mean reward).  On a terminal these are tqdm bars; elsewhere (a
log file, CI, a test) each change is one plain line, at most one per job every ``interval``
seconds plus every job's first and last, so a log shows the counts moving.

Rates are seconds per unit of work on one job, measured while the workers share the machine as
a campaign runs them (the keys: latent_campaign.schedule).  Each rate comes from, in this
order: what this campaign has measured so far, this machine's rates file (every campaign adds
its measurements: ``$LP_RATES_FILE``, default ``$XDG_CACHE_HOME/latent_campaign/rates.json``;
one entry per device, cpu or cuda), and the reference rates (config/reference_rates.json:
measured by scripts/calibrate_rates.py from real campaigns on the machine it describes, CPU
only).  The projection (:func:`projected`) schedules the profile's jobs on the workers
(latent_campaign.schedule.simulate): stages overlap, so it projects each stage's time as the
manifest measures it and the campaign's wall time, not their sum.
"""
from __future__ import annotations

import datetime as dt
import os
from pathlib import Path
import sys
import threading
import time
from typing import Any, Sequence

from tqdm import tqdm

from latent_campaign.schedule import STAGE_ORDER, plan_jobs, simulate
from latent_policy_commander.processes import share_file
from latent_policy_common.files import read_json, write_json

REFERENCE_FILE = 'config/reference_rates.json'
# A rate measured while the machine ran more than this many runnable tasks per core (the
# 1-minute load average, sampled as the campaign measures) says more about the other work than
# about this machine: it is saved with its load and not used to project (the reference is).
# A campaign alone on its machine, one worker per core, runs at ~1-1.5.
MAX_LOAD_PER_CORE = 2.0
# Epoch rates are seconds per epoch per 1000 demonstrations; on a smaller data set the
# per-epoch overheads dominate (the tiny profile's 400: 3-4x the 15750-demonstration rate), so
# they are not saved from one.
MIN_EPOCH_RATE_DEMOS = 1000
EPOCH_RATES = ('vae_epoch', 'gan_epoch')


def reference() -> dict:
    """config/reference_rates.json: {'machine': {...}, 'measured', 'campaigns', 'rates'}
    (installed to share/latent_campaign/; read from the source tree outside an install)."""
    try:
        path = share_file('latent_campaign', REFERENCE_FILE)
    except (FileNotFoundError, RuntimeError, KeyError):
        path = Path(__file__).resolve().parents[1] / REFERENCE_FILE
    try:
        return read_json(path)
    except (FileNotFoundError, ValueError):
        return {'rates': {}}


def describe_machine(m: dict) -> str:
    return (f'{m.get("cores", "?")} cores, {m.get("cpu_model", "?")}, torch CPU capability '
            f'{m.get("torch_cpu_capability", "?")}')


def this_machine() -> dict:
    """Cores, CPU model and torch's CPU capability (what the rates depend on)."""
    model = '?'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    try:
        # deferred: torch costs ~3.3 s of import (python -c after importing
        # latent_campaign.campaign, median of 5 runs under load), which campaign --help,
        # --print-config and the campaign's ROS-free profile tests never need
        import torch
        cap, version = torch.backends.cpu.get_cpu_capability(), str(torch.__version__)
    except (ImportError, AttributeError):
        cap, version = '?', '?'
    return {'cores': os.cpu_count(), 'cpu_model': model, 'torch_cpu_capability': cap,
            'torch': version}


def rates_file() -> Path:
    env = os.environ.get('LP_RATES_FILE')
    if env:
        return Path(env)
    cache = os.environ.get('XDG_CACHE_HOME') or os.path.join(Path.home(), '.cache')
    return Path(cache) / 'latent_campaign' / 'rates.json'


def load_per_core() -> float | None:
    """The 1-minute load average per core (None where the system has none)."""
    try:
        return os.getloadavg()[0] / (os.cpu_count() or 1)
    except (OSError, AttributeError):
        return None


def usable(entry: dict) -> bool:
    """Whether a rates-file entry may project: measured at a known load of at most
    MAX_LOAD_PER_CORE (entries written before loads were recorded are not used)."""
    load = entry.get('load_per_core')
    return load is not None and float(load) <= MAX_LOAD_PER_CORE


def device_kind(device: str) -> str:
    """'cuda' or 'cpu': the kind of device the trainings of ``--device`` run on."""
    if device == 'cpu':
        return 'cpu'
    if device.startswith('cuda'):
        return 'cuda'
    import torch  # deferred: only --device auto asks torch (see this_machine)
    return 'cuda' if torch.cuda.is_available() else 'cpu'


class TrainingLogTail:
    """New rows of a training's CSV log (generative_models.training writes one per epoch and
    rewrites the file with its history when a training resumes)."""

    def __init__(self, path: Path):
        self.path, self._offset = path, 0
        self._inode: int | None = None
        self._header: list[str] | None = None
        self._last_epoch = 0

    def rows(self) -> list[dict[str, str]]:
        try:
            st = self.path.stat()
            if st.st_ino != self._inode or st.st_size < self._offset:
                self._inode, self._offset, self._header = st.st_ino, 0, None
            with open(self.path, 'rb') as f:
                f.seek(self._offset)
                chunk = f.read()
        except FileNotFoundError:
            return []
        end = chunk.rfind(b'\n') + 1  # a row still being written waits for the next call
        self._offset += end
        out: list[dict[str, str]] = []
        for line in chunk[:end].decode().splitlines():
            if not line:
                continue
            cells = line.split(',')
            if self._header is None:
                self._header = cells
                continue
            row = dict(zip(self._header, cells))
            if int(row['epoch']) > self._last_epoch:  # rows of a resumed history come again
                self._last_epoch = int(row['epoch'])
                out.append(row)
        return out


def format_duration(seconds: float | None) -> str:
    if seconds is None:
        return '?'
    s = int(round(seconds))
    if s < 90:
        return f'{s} s'
    if s < 5400:
        return f'{s / 60:.0f} min'
    return f'{s / 3600:.1f} h'


class Rates:
    """Seconds per unit of work: measured here, on this machine before, or the reference."""

    def __init__(self, device_kind: str, path: Path | None = None):
        self.device_kind, self.path = device_kind, path or rates_file()
        try:
            self.machine = read_json(self.path)
        except (FileNotFoundError, ValueError):
            self.machine = {}
        self.sums: dict[str, list[float]] = {}  # key -> [seconds, units] measured here
        self._loads: list[float] = []  # load average per core, sampled at each measurement
        self.dataset_size: int | None = None  # the campaign's demonstrations (epoch rates)
        self._lock = threading.Lock()  # measured from the jobs' threads
        ref = reference()
        self.reference = {k: float(v) for k, v in ref.get('rates', {}).items()}
        self.reference_machine = ref.get('machine', {})
        self.reference_source = (f'reference: {describe_machine(ref.get("machine", {}))} '
                                 f'({ref.get("measured", "?")})')

    def measure(self, key: str, seconds: float, units: float) -> None:
        if seconds > 0 and units > 0:
            load = load_per_core()
            with self._lock:
                s = self.sums.setdefault(key, [0.0, 0.0])
                s[0] += seconds
                s[1] += units
                if load is not None:
                    self._loads.append(load)

    def set(self, key: str, seconds: float, units: float) -> None:
        """This campaign's measurement of ``key``, replacing what was measured before (the
        timeline's records, latent_campaign.timeline.measured_rates)."""
        if seconds > 0 and units > 0:
            with self._lock:
                self.sums[key] = [seconds, units]

    def load(self) -> float | None:
        """The mean load average per core while this campaign measured (None: not sampled)."""
        with self._lock:
            return sum(self._loads) / len(self._loads) if self._loads else None

    def value(self, device_kind: str | None = None):
        """``get`` without the source: key -> seconds per unit or None (for the schedule)."""
        return lambda key: self.get(key, device_kind)[0]

    def get(self, key: str, device_kind: str | None = None) -> tuple[float | None, str]:
        kind = device_kind or self.device_kind
        with self._lock:
            mine = list(self.sums[key]) if key in self.sums else None
        if kind == self.device_kind and mine is not None:
            return mine[0] / mine[1], 'measured by this campaign'
        entry = self.machine.get(kind, {}).get(key)
        if entry and usable(entry):
            return float(entry['value']), f'this machine, {entry["measured"]}'
        if kind == 'cpu' and key in self.reference:
            return self.reference[key], self.reference_source
        return None, 'not measured'

    def save(self) -> None:
        """Add this campaign's measurements to the machine's rates file."""
        if not self.sums:
            return
        now = dt.datetime.now(dt.timezone.utc).isoformat(timespec='seconds')
        try:
            data = read_json(self.path)
        except (FileNotFoundError, ValueError):
            data = {}
        entries = data.setdefault(self.device_kind, {})
        load = self.load()
        with self._lock:
            sums = dict(self.sums)
        for key, (sec, units) in sums.items():
            if key in EPOCH_RATES and (self.dataset_size or 0) < MIN_EPOCH_RATE_DEMOS:
                continue
            new = {'value': sec / units, 'measured': now,
                   'load_per_core': None if load is None else round(load, 2)}
            if usable(new) or not usable(entries.get(key) or {}):
                entries[key] = new  # a rate measured under load never replaces a usable one
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            write_json(self.path, data)
        except OSError:
            pass  # a read-only home only loses the projection for next time


def projected(profile, rates: Rates, jobs: int, device_kind: str | None = None,
              stages: Sequence[str] | None = None, item_done=None) -> dict | None:
    """The projected schedule of a campaign run (latent_campaign.schedule.simulate): its
    stages' (start, end) and its wall time; None when a rate is not known."""
    todo = list(stages if stages is not None else STAGE_ORDER)
    return simulate(profile, plan_jobs(profile, todo, item_done), todo,
                    rates.value(device_kind), jobs)


def projection(profile, rates: Rates, jobs: int, device_kind: str | None = None
               ) -> dict[str, tuple[float | None, str]]:
    """Projected seconds per long stage of ``profile`` (as the manifest measures a stage: its
    first job's start to its end) and where the rates come from."""
    kind = device_kind or rates.device_kind
    sim = projected(profile, rates, jobs, kind)
    src = rates.get('graph_up/policy', kind)[1]
    out: dict[str, tuple[float | None, str]] = {}
    for stage in ('models', 'evaluation', 'policies', 'baseline', 'faithful_em'):
        if stage == 'baseline' and not profile.baseline.enabled or (
                stage == 'faithful_em' and not profile.faithful_em.seeds):
            continue
        span = sim['stages'].get(stage) if sim else None
        out[stage] = (None if span is None else span[1] - span[0], src)
    return out


def projection_lines(profile, rates: Rates, jobs: int) -> list[str]:
    """'<profile> profile on this machine: about N min of wall time (stages ...)' and the same
    with a GPU."""
    lines = []
    for kind, where in (('cpu', 'on this machine (CPU)'), ('cuda', 'with a GPU')):
        sim = projected(profile, rates, jobs, kind)
        if sim is None:
            lines.append(f'[campaign] {profile.name} profile {where}: not measured yet (no '
                         f'{kind} rates in {rates.path})')
            continue
        parts = ', '.join(f'{s} {format_duration(b - a)}' for s, (a, b) in
                          sim['stages'].items() if s not in ('dataset', 'analysis', 'report')
                          and any(j.job.stage == s for j in sim['jobs']))
        lines.append(f'[campaign] {profile.name} profile {where}: about '
                     f'{format_duration(sim["wall"])} of wall time on {jobs} workers (stages '
                     f'overlap: {parts})')
        sources = sorted({rates.get(k, kind)[1] for k in (
            'vae_epoch', 'graph_up/policy', f'latent_episode/b{profile.em.batch_size}')})
        lines.append('[campaign]   rates from ' + '; '.join(sources))
        skipped = sorted(k for k, e in rates.machine.get(kind, {}).items() if not usable(e))
        if skipped:
            lines.append(f'[campaign]   not used: {len(skipped)} rates in {rates.path} measured '
                         f'under load (above {MAX_LOAD_PER_CORE:g} per core) or with no load '
                         'recorded')
        if kind == 'cpu' and rates.reference_source in sources:
            here = describe_machine(this_machine())
            if here != describe_machine(rates.reference_machine):
                lines.append(f"[campaign]   this machine ({here}) is not the reference's: "
                             f'the next projection uses what this campaign measures')
    return lines


def comparison_table(projected_s: dict[str, float], measured_s: dict[str, float]
                     ) -> tuple[list[str], dict[str, float]]:
    """The lines of 'projected vs measured' per stage (and the run's wall time) and the ratios
    measured / projected."""
    ratios = {s: measured_s[s] / projected_s[s] for s in measured_s
              if projected_s.get(s) and s in projected_s}
    lines = [f'[campaign] {"stage":<12} {"projected":>10} {"measured":>10} {"ratio":>6}']
    for s, m in measured_s.items():
        pr = projected_s.get(s)
        lines.append(f'[campaign] {s:<12} {format_duration(pr) if pr is not None else "-":>10} '
                     f'{format_duration(m):>10} '
                     f'{f"{ratios[s]:.2f}" if s in ratios else "-":>6}')
    return lines, ratios


class Board:
    """The campaign bar, the stage bar and one line per running job (epoch / iteration and
    loss / reward); an ETA for the stage and for the campaign."""

    def __init__(self, tty: bool | None = None, stream=None, interval: float = 2.0):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval = interval
        self.jobs: dict[str, dict] = {}
        self.stage_name = ''
        self.stage_eta: float | None = None
        self.campaign_eta: float | None = None
        self.unmeasured: list[str] = []
        self._bars: dict[str, Any] = {}  # tqdm bars
        self._overall = None
        self._stage_bar = None
        self._stage_done = self._stage_total = 0
        self._lock = threading.RLock()  # jobs report from their own threads

    # --- plain lines -------------------------------------------------------------------------
    def write(self, line: str) -> None:
        with self._lock:
            if self.tty:
                tqdm.write(line, file=self.stream)
            else:
                print(line, file=self.stream, flush=True)

    def _eta_text(self) -> str:
        more = f' + {", ".join(self.unmeasured)}' if self.unmeasured else ''
        return (f'ETA stage {format_duration(self.stage_eta)}, campaign '
                f'{format_duration(self.campaign_eta)}{more}')

    # --- the campaign and the stage ----------------------------------------------------------
    def campaign(self, total_stages: int) -> None:
        with self._lock:
            if self.tty:
                self._overall = tqdm(total=total_stages, desc='campaign', position=0,
                                     unit='stage', file=self.stream,
                                     bar_format='{l_bar}{bar}| {n_fmt}/{total_fmt} stages '
                                                '[{elapsed}] {postfix}')

    def stage_done(self) -> None:
        with self._lock:
            if self._overall is not None:
                self._overall.update()

    def stage(self, name: str, total: int, done: int, unit: str) -> None:
        with self._lock:
            self.end_stage()
            self.stage_name, self._stage_total, self._stage_done = name, total, done
            if self.tty:
                self._stage_bar = tqdm(total=total, initial=done, desc=name, position=1,
                                       leave=False, unit=unit, file=self.stream)
                if self._overall is not None:
                    self._overall.set_postfix_str(name)
            else:
                self.write(f'[progress] {name}: {done}/{total} {unit}s')

    def item_done(self) -> None:
        with self._lock:
            self._stage_done += 1
            if self._stage_bar is not None:
                self._stage_bar.update()
            else:
                self.write(f'[progress] {self.stage_name}: {self._stage_done}/'
                           f'{self._stage_total} done | {self._eta_text()}')

    def eta(self, stage_s: float | None, campaign_s: float | None,
            unmeasured: Sequence[str] = ()) -> None:
        """ETAs in seconds; ``unmeasured``: later stages without a rate (not in the sum)."""
        with self._lock:
            self.stage_eta, self.campaign_eta = stage_s, campaign_s
            self.unmeasured = list(unmeasured)
            if self._overall is not None:
                self._overall.set_postfix_str(f'{self.stage_name} | {self._eta_text()}',
                                              refresh=False)

    def end_stage(self) -> None:
        """Closes the stage bar and the lines of the stage's jobs (those of a later stage that
        already run, e.g. an evaluation whose model is trained, stay)."""
        with self._lock:
            for key, j in list(self.jobs.items()):
                if j.get('stage') in (None, self.stage_name):
                    self.job_end(key)
            if self._stage_bar is not None:
                self._stage_bar.close()
                self._stage_bar = None

    def close(self) -> None:
        with self._lock:
            self.end_stage()
            if self._overall is not None:
                self._overall.close()
                self._overall = None

        # --- one line per running job ------------------------------------------------------------
    def job_start(self, key: str, total: int, unit: str, stage: str | None = None) -> None:
        """``stage``: the job's own stage when it runs before the board reached it."""
        with self._lock:
            self.jobs[key] = {'n': 0, 'total': total, 'unit': unit, 'text': '', 'shown': 0.0,
                              'stage': stage}
            if self.tty:
                used = {b.pos for b in self._bars.values()}
                pos = next(k for k in range(2, 3 + len(used)) if k not in used and -k not in used)
                self._bars[key] = tqdm(total=total, desc=f'  {key}', unit=unit, leave=False,
                                       position=pos, file=self.stream)

    def job(self, key: str, n: int, text: str = '') -> None:
        with self._lock:
            j = self.jobs.get(key)
            if j is None:
                return
            reached = 0 < j['total'] <= n and j['n'] < j['total']  # always show the last one
            j['n'], j['text'] = n, text
            bar = self._bars.get(key)
            if bar is not None:
                bar.n = n
                bar.set_postfix_str(text, refresh=False)
                bar.refresh()
                return
            now = time.monotonic()
            if now - j['shown'] >= self.interval or reached:
                j['shown'] = now
                count = f'{j["unit"]} {n}/{j["total"]} ' if j['total'] else ''
                self.write(f'[progress] {j["stage"] or self.stage_name}: {key} {count}{text} | '
                           f'{self._eta_text()}')

    def job_end(self, key: str) -> None:
        with self._lock:
            self.jobs.pop(key, None)
            bar = self._bars.pop(key, None)
            if bar is not None:
                bar.close()

    def running(self) -> list[str]:
        with self._lock:
            return list(self.jobs)


class EpisodeJobs:
    """Policy runs on the board: a line per running run (EM iteration, episodes, mean reward,
    from the trainer's action feedback), the per-episode rate and the stage's ETA."""

    def __init__(self, board: Board, rates: Rates, rate_key: str, episodes: dict[str, int],
                 workers: int, on_eta):
        self.board, self.rates, self.rate_key = board, rates, rate_key
        self.left = dict(episodes)  # run key -> episodes still to train
        self.workers, self.on_eta = max(1, workers), on_eta
        self._last: dict[str, tuple[float, int]] = {}
        self._lock = threading.RLock()  # feedback comes on the executor's threads
        self.stage: str | None = None  # the board's line label when the stage runs early

    def start(self, key: str, iterations: int) -> None:
        with self._lock:
            self.board.job_start(key, iterations, 'iteration', stage=self.stage)
            self.eta()

    def feedback(self, key: str, f) -> None:
        """``f``: a TrainPolicy feedback (iteration, iterations, episodes, mean_reward).  The
        rate is measured between feedbacks: a run's first iteration also holds its start-up
        (and a resumed run's first feedback counts the episodes of its earlier attempt)."""
        with self._lock:
            now, episodes = time.monotonic(), int(f.episodes)
            if key in self._last:
                t, before = self._last[key]
                self.rates.measure(self.rate_key, now - t, episodes - before)
            if key in self.left:
                new = episodes - self._last.get(key, (0.0, 0))[1]
                self.left[key] = max(0, self.left[key] - new)
            self._last[key] = (now, episodes)
            self.board.job(key, int(f.iteration), f'episodes {int(f.episodes)} mean reward '
                                                  f'{f.mean_reward:.3f}')
            self.eta()

    def done(self, key: str) -> None:
        with self._lock:
            self.left.pop(key, None)
            self.board.job_end(key)
            self.board.item_done()
            self.eta()

    def eta(self) -> None:
        with self._lock:
            rate, _ = self.rates.get(self.rate_key)
            self.on_eta(None if rate is None else
                        rate * sum(self.left.values()) / min(self.workers, max(1, len(self.left))))
