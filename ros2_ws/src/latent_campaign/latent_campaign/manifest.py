"""The campaign manifest: config, seeds, versions and per-stage status, written atomically.

Re-running a campaign resumes at the first unfinished stage; a failed stage records which and
why, and leaves the finished ones intact.  A stage stopped by SIGINT / SIGTERM is 'interrupted'
(not failed): the signal and the items that were running are recorded, and the rerun resumes it.
"""
from __future__ import annotations

import datetime as dt
from pathlib import Path
import platform
from typing import Any

from latent_campaign.profiles import Profile, differences, merge, stored_config
from latent_policy_common.files import package_versions, read_json, write_json

PENDING, RUNNING, DONE, FAILED = 'pending', 'running', 'done', 'failed'
INTERRUPTED = 'interrupted'
CONFIG_FILE = 'config.yaml'  # the resolved configuration, next to manifest.json
VERSIONED = ('ros-jazzy-rclpy', 'torch', 'pybullet', 'numpy', 'scipy', 'scikit-learn',
             'rosbags', 'opencv-python-headless', 'rtb-data')


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec='seconds')


class Manifest:
    def __init__(self, path: Path, data: dict[str, Any]):
        self.path, self.data = path, data

    @classmethod
    def open(cls, folder: Path, profile: Profile, stages: list[str]) -> 'Manifest':
        """The folder's manifest, created with the resolved configuration of ``profile``
        (``config``: Profile.to_dict), or the existing one when it holds the same
        configuration; another configuration is a ValueError naming the keys that differ.
        A key the stored config lacks (a field added after the folder was started) compares
        as the field's default, so older campaigns still resume; a config stored in the
        older flat form is read as its nested equivalent (profiles.stored_config) and kept in
        today's form."""
        path = folder / 'manifest.json'
        config = profile.to_dict()
        if path.exists():
            data = read_json(path)
            defaults = Profile(name=profile.name).to_dict()
            stored = merge(defaults, stored_config(data['config']))
            changed = differences(stored, config)
            if changed:
                kept = folder / CONFIG_FILE
                raise ValueError(
                    f'{folder} holds a campaign with another configuration (profile '
                    f'{data["config"].get("name")!r}; stored -> now: {"; ".join(changed)}); '
                    'use a new --output folder or --fresh'
                    + (f', or resume it with --config {kept}' if kept.is_file() else ''))
            data['config'] = config
            # A stage added to the campaign after this folder was started runs on resume.
            for s in stages:
                data['stages'].setdefault(s, {'status': PENDING})
        else:
            data = {
                'created': _now(), 'config': config, 'seed': profile.seed,
                'versions': package_versions(*VERSIONED),
                'python': platform.python_version(),
                'stages': {s: {'status': PENDING} for s in stages},
            }
        m = cls(path, data)
        m.save()
        (folder / CONFIG_FILE).write_text(
            '# The resolved configuration of this campaign (manifest.json "config").\n'
            '# Resume or reproduce it: campaign --config <this file> --output <folder>\n'
            + profile.to_yaml())
        return m

    def save(self) -> None:
        write_json(self.path, self.data)

    def status(self, stage: str) -> str:
        return self.data['stages'][stage]['status']

    def start(self, stage: str) -> None:
        self.data['stages'][stage] = {'status': RUNNING, 'started': _now()}
        self.save()

    def finish(self, stage: str, seconds: float, **info: Any) -> None:
        entry = self.data['stages'][stage]
        entry.update(status=DONE, finished=_now(), seconds=round(seconds, 2), **info)
        self.save()

    def fail(self, stage: str, seconds: float, error: str) -> None:
        entry = self.data['stages'][stage]
        entry.update(status=FAILED, finished=_now(), seconds=round(seconds, 2), error=error)
        self.save()

    def interrupt(self, stage: str, seconds: float, signal_name: str,
                  items: list[str]) -> None:
        """``stage`` was stopped by ``signal_name`` while ``items`` ran (kept for the resume)."""
        entry = self.data['stages'][stage]
        entry.update(status=INTERRUPTED, finished=_now(), seconds=round(seconds, 2),
                     signal=signal_name, interrupted_items=list(items))
        self.save()
