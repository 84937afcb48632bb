"""ROS 2 bags in MCAP storage (rosbag2 format version 9, as ``ros2 bag record`` writes by
default), written and read with the rosbags library, no ROS needed.  ROS-free core of the
recorder node and of the offline replay.

Crash safety: a bag is written as a rosbag2 *split* bag.  Each split (``<name>_<i>.mcap``) is a
complete MCAP file written by rosbags into a hidden folder and moved into the bag when it is
closed; ``metadata.yaml`` is then rewritten atomically to list every closed split.  A recorder
killed at any moment therefore leaves a bag that opens with every message up to its last
split (its last flush); ``flush()`` closes the current split on demand (the recorder flushes
every ``split_seconds``).
"""
from __future__ import annotations

from dataclasses import dataclass
import logging
import os
from pathlib import Path
import shutil
from typing import Iterable, Iterator

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
import yaml

log = logging.getLogger(__name__)

CUSTOM_PACKAGE = 'latent_policy_msgs'


def find_msg_dir(package: str = CUSTOM_PACKAGE) -> Path:
    """The installed ``share/<package>/msg`` folder (searched on AMENT_PREFIX_PATH), else the
    source folder of this checkout."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        cand = Path(prefix) / 'share' / package / 'msg'
        if prefix and cand.is_dir():
            return cand
    src = Path(__file__).resolve().parents[2] / package / 'msg'  # source checkout
    if src.is_dir():
        return src
    raise FileNotFoundError(f'no msg folder of {package} on AMENT_PREFIX_PATH; source '
                            'scripts/env.sh after building the workspace')


def make_typestore(msg_dir: Path | None = None):
    """A Jazzy typestore with every latent_policy_msgs message registered, so that the bag
    carries their full definitions and RIHS01 hashes."""
    store = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = msg_dir or find_msg_dir()
    types = {}
    for f in sorted(msg_dir.glob('*.msg')):
        types.update(get_types_from_msg(f.read_text(), f'{CUSTOM_PACKAGE}/msg/{f.stem}'))
    store.register(types)
    return store


def normalise_type(msgtype: str) -> str:
    """'pkg/Name' or 'pkg/msg/Name' -> 'pkg/msg/Name'."""
    parts = msgtype.split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return msgtype


@dataclass
class _Split:
    writer: Writer
    tmpdir: Path
    index: int
    connections: dict
    count: int = 0


class SplitBagWriter:
    """Append raw CDR messages to a crash-safe split MCAP bag."""

    def __init__(self, path: str | os.PathLike, typestore=None, overwrite: bool = False):
        self.path = Path(path)
        if self.path.exists():
            if not overwrite and any(self.path.iterdir()):
                raise FileExistsError(f'bag {self.path} exists; choose another path')
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)
        self.typestore = typestore or make_typestore()
        self.topics: dict[str, str] = {}  # topic -> msgtype
        self._split: _Split | None = None
        self._next_index = 0
        self._files: list[dict] = []
        self._topic_counts: dict[str, dict] = {}
        self.message_count = 0
        self.bytes_written = 0

    def add_topic(self, topic: str, msgtype: str) -> None:
        msgtype = normalise_type(msgtype)
        if msgtype not in self.typestore.types:
            raise ValueError(f'unknown message type {msgtype} for {topic}')
        self.topics[topic] = msgtype

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        if topic not in self.topics:
            raise KeyError(f'topic {topic} was not added')
        split = self._split or self._open_split()
        conn = split.connections.get(topic)
        if conn is None:
            conn = split.writer.add_connection(topic, self.topics[topic],
                                               typestore=self.typestore)
            split.connections[topic] = conn
        split.writer.write(conn, int(timestamp_ns), data)
        split.count += 1
        self.message_count += 1
        self.bytes_written += len(data)

    def _open_split(self) -> _Split:
        idx = self._next_index
        self._next_index += 1
        tmp = self.path / f'.split_{idx}'
        if tmp.exists():
            shutil.rmtree(tmp)
        writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        self._split = _Split(writer, tmp, idx, {})
        return self._split

    def flush(self) -> None:
        """Close the current split and publish it in metadata.yaml."""
        split, self._split = self._split, None
        if split is None:
            return
        split.writer.close()
        meta = yaml.safe_load((split.tmpdir / 'metadata.yaml').read_text())
        info = meta['rosbag2_bagfile_information']
        name = f'{self.path.name}_{split.index}.mcap'
        os.replace(split.tmpdir / f'{split.tmpdir.name}.mcap', self.path / name)
        shutil.rmtree(split.tmpdir)
        f = info['files'][0]
        f['path'] = name
        self._files.append(f)
        for entry in info['topics_with_message_count']:
            topic = entry['topic_metadata']['name']
            if topic in self._topic_counts:
                self._topic_counts[topic]['message_count'] += entry['message_count']
            else:
                self._topic_counts[topic] = entry
        self._write_metadata(info)

    def _write_metadata(self, template: dict) -> None:
        start = min(f['starting_time']['nanoseconds_since_epoch'] for f in self._files)
        end = max(f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                  for f in self._files)
        info = dict(template)
        info.update(
            files=self._files,
            relative_file_paths=[f['path'] for f in self._files],
            message_count=sum(f['message_count'] for f in self._files),
            starting_time={'nanoseconds_since_epoch': start},
            duration={'nanoseconds': end - start},
            topics_with_message_count=list(self._topic_counts.values()),
        )
        tmp = self.path / '.metadata.yaml.tmp'
        tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))
        os.replace(tmp, self.path / 'metadata.yaml')

    def close(self) -> None:
        self.flush()

    def __enter__(self) -> 'SplitBagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class BagMessage:
    topic: str
    msgtype: str
    timestamp: int
    msg: object


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None
             ) -> Iterator[BagMessage]:
    """Every message of a bag (all its splits), decoded with the definitions stored in the bag
    itself (no ROS, no installed message packages needed)."""
    path = Path(path)
    if not (path / 'metadata.yaml').is_file():
        raise FileNotFoundError(f'{path} is not a rosbag2 bag (no metadata.yaml); a recorder '
                                'killed before its first flush leaves none')
    store = get_typestore(Stores.EMPTY)
    with Reader(path) as reader:
        types = {}
        for conn in reader.connections:
            types.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        store.register(types)
        wanted = [c for c in reader.connections if topics is None or c.topic in set(topics)]
        for conn, ts, data in reader.messages(connections=wanted):
            yield BagMessage(conn.topic, conn.msgtype, ts, store.deserialize_cdr(data,
                                                                                  conn.msgtype))


def bag_summary(path: str | os.PathLike) -> dict:
    """Topics, counts and sizes of a bag (for the report)."""
    path = Path(path)
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    size = sum((path / f).stat().st_size for f in meta['relative_file_paths'])
    return {
        'path': str(path), 'bytes': size, 'message_count': meta['message_count'],
        'duration_s': meta['duration']['nanoseconds'] * 1e-9, 'splits': len(meta['files']),
        'topics': {t['topic_metadata']['name']: {'type': t['topic_metadata']['type'],
                                                 'count': t['message_count']}
                   for t in meta['topics_with_message_count']},
    }
