"""Run folders: config, learning curve, per-iteration checkpoints, resume.

Layout of ``run_dir`` (docs/design.md "Artifacts": policies/<model>/<seed>/):

* ``config.json`` -- the EMConfig of the run.  A folder that already holds a run is resumed;
  its config must equal the requested one except for ``RESUMABLE_FIELDS`` (nothing is
  overwritten silently: a mismatch raises ValueError); a field missing from an older
  config.json counts as its default.
* ``checkpoints/iter_000007.pt`` -- the trainer's complete state after 7 completed iterations
  (networks, optimisers, M-step buffer, logs), written atomically (temp + os.replace) after
  every iteration; the newest ``keep_checkpoints`` are kept.  Loads with weights_only=True.
* ``log.jsonl`` and ``learning_curve.csv`` -- one row per completed iteration, rewritten
  atomically from the checkpoint's logs, so they never disagree with the checkpoint.
* ``result.json`` -- the summary returned by :func:`run_training`.

Crash safety: the checkpoint is the single source of truth.  A crash during iteration k + 1
leaves checkpoint k; resuming loads it and runs iteration k + 1 again from its derived seeds
(same scenes, same noise), so no finished iteration is lost or repeated and the curve continues
exactly.  Episodes of the interrupted iteration may have been published once already.
"""
from __future__ import annotations

import csv
import io
import json
import logging
import os
from pathlib import Path
import re
from typing import Any, Callable, Optional

import torch

from em_trainer.em import EMConfig, EMTrainer, EpisodeBatch, IterationLog, summarize
from em_trainer.environment import Environment
from latent_policy_common.files import atomic_write, read_json, write_json

logger = logging.getLogger('em_trainer')

RESUMABLE_FIELDS = ('iterations', 'reward_target', 'keep_checkpoints')
_CHECKPOINT_RE = re.compile(r'^iter_(\d{6})\.pt$')


class RunFolder:
    """One training run's folder (see module docstring)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.config_path = self.path / 'config.json'
        self.checkpoint_dir = self.path / 'checkpoints'
        self.log_path = self.path / 'log.jsonl'
        self.csv_path = self.path / 'learning_curve.csv'
        self.result_path = self.path / 'result.json'

    def checkpoints(self) -> list[tuple[int, Path]]:
        """(completed iterations, path) of every checkpoint, oldest first."""
        if not self.checkpoint_dir.is_dir():
            return []
        found = []
        for p in self.checkpoint_dir.iterdir():
            m = _CHECKPOINT_RE.match(p.name)
            if m:
                found.append((int(m.group(1)), p))
        return sorted(found)

    def stored_config(self) -> Optional[dict[str, Any]]:
        """The run's config.json (None when there is none); ValueError naming the file when it
        is not a JSON object (a corrupt or foreign file is never taken for a run)."""
        if not self.config_path.exists():
            return None
        try:
            stored = read_json(self.config_path)
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise ValueError(f'{self.config_path} does not load ({type(e).__name__}: '
                             f'{str(e)[:200]}); remove the run folder or use another '
                             'output_dir') from None
        if not isinstance(stored, dict):
            raise ValueError(f'{self.config_path} holds a {type(stored).__name__}, not an '
                             'EMConfig object; remove the run folder or use another output_dir')
        return stored

    def prepare(self, config: EMConfig) -> bool:
        """Create the folder or check it against ``config``; True when a run exists to resume."""
        stored = self.stored_config()
        if stored is not None:
            wanted = config.to_dict()
            # a field added since the run was written has its default there (trajectory_basis)
            defaults = EMConfig().to_dict()
            stored = {**{k: defaults[k] for k in set(defaults) - set(stored)}, **stored}
            diff = sorted(k for k in set(stored) | set(wanted)
                          if k not in RESUMABLE_FIELDS and stored.get(k) != wanted.get(k))
            if diff:
                raise ValueError(f'{self.path} holds a run with a different config '
                                 f'(fields {diff}); use another output folder')
            if stored != wanted:
                write_json(self.config_path, wanted)
            return True
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.config_path, config.to_dict())
        return False

    def save(self, trainer: EMTrainer) -> Path:
        """Atomically write the checkpoint of ``trainer.iteration`` and the learning curve."""
        state = trainer.state_dict()
        path = self.checkpoint_dir / f'iter_{trainer.iteration:06d}.pt'
        atomic_write(path, lambda f: torch.save(state, f))
        self.write_logs(trainer.logs)
        keep = trainer.config.keep_checkpoints
        if keep > 0:
            for _, old in self.checkpoints()[:-keep]:
                old.unlink()
        return path

    def load_latest(self, trainer: EMTrainer) -> Optional[Path]:
        """Load the newest checkpoint into ``trainer``; None when there is none."""
        found = self.checkpoints()
        if not found:
            return None
        iteration, path = found[-1]
        state = torch.load(path, weights_only=True)
        if int(state['iteration']) != iteration:
            raise ValueError(f'{path} holds iteration {state["iteration"]}, not {iteration}')
        trainer.load_state_dict(state)
        self.write_logs(trainer.logs)  # the log may lag the checkpoint after a crash
        return path

    def write_logs(self, logs: list[IterationLog]) -> None:
        rows = [log.as_dict() for log in logs]
        atomic_write(self.log_path, lambda f: f.write(''.join(
            json.dumps(r, sort_keys=True) + '\n' for r in rows)), mode='w')
        buf = io.StringIO()
        if rows:
            writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        atomic_write(self.csv_path, lambda f: f.write(buf.getvalue()), mode='w')

    def read_logs(self) -> list[dict[str, Any]]:
        if not self.log_path.exists():
            return []
        with open(self.log_path) as f:
            return [json.loads(line) for line in f if line.strip()]


def run_training(env: Environment, config: EMConfig, run_dir: str | os.PathLike,
                 on_iteration: Optional[Callable[[IterationLog], None]] = None,
                 on_episodes: Optional[Callable[[EpisodeBatch], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> dict[str, Any]:
    """Train (or resume) one EM run in ``run_dir`` up to ``config.iterations`` iterations.

    ``on_iteration(log)`` is called after each iteration's checkpoint is on disk;
    ``on_episodes(batch)`` once per iteration with its N episodes; ``should_stop()`` is polled
    before each iteration (cancellation: the run stays resumable).

    Returns a dict: max_average_reward, mean_rewards, success_rates, episodes (cumulative, per
    iteration), episodes_to_target (-1 if not reached), iterations_completed, stopped,
    run_dir.  Also written to result.json.
    """
    folder = RunFolder(run_dir)
    resuming = folder.prepare(config)
    trainer = EMTrainer(env, config)
    if resuming:
        path = folder.load_latest(trainer)
        if path is not None:
            logger.info('resuming %s from %s: %d of %d iterations done, %d episodes used',
                        folder.path, path.name, trainer.iteration, config.iterations,
                        trainer.logs[-1].episodes if trainer.logs else 0)
        else:
            logger.info('resuming %s: no checkpoint yet, starting at iteration 0', folder.path)
    stopped = False
    while trainer.iteration < config.iterations:
        if should_stop is not None and should_stop():
            stopped = True
            break
        log = trainer.run_iteration(on_episodes)
        folder.save(trainer)
        if on_iteration is not None:
            on_iteration(log)
    result = summarize(trainer.logs, config.reward_target)
    result.update(stopped=stopped, run_dir=str(folder.path), method=config.method)
    write_json(folder.result_path, result)
    return result
