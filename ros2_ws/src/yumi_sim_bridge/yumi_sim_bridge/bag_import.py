"""Import recorded demonstrations from a ROS 2 bag: ``build_demonstrations --from-bag``.

How a user with a real YuMi trains on their own kinesthetic demonstrations: record the arm's
``sensor_msgs/JointState`` (or ``trajectory_msgs/JointTrajectory``) while teaching, bringing the
arm back to ``contracts.HOME_POSE`` between demonstrations, then::

    build_demonstrations --from-bag BAG --topic /joint_states --output DIR

BAG is a rosbag2 folder (metadata.yaml; MCAP or sqlite3 storage, split bags included) or a bare
``.mcap`` file as Foxglove writes it.  Messages are decoded with the definitions stored in the
bag (no ROS needed).  ROS-free core (rosbags, mcap).

Samples.  Each JointState gives one sample (t, q) in the contract's joint order, matched by
name, with t its header stamp (the bag's receive time where the stamp is zero).  Each point of a
JointTrajectory gives a sample at stamp + time_from_start; a trajectory whose points carry only
velocities (the project's controller topic) is integrated from HOME_POSE, the velocity of a
point acting over the interval that ends at its time.  Each JointTrajectory message is cut on
its own; a JointState stream is cut as one.

The bag is **refused as a whole** (BagRefused, exit status 2, the reason printed) when the topic
is missing or of another type, a message lacks one of the right arm's joints
(contracts.JOINT_NAMES), names a joint that is not a YuMi joint (the left arm's
``yumi_joint_*_l`` and the grippers' joints are ignored), or holds a position beyond the joint
limits (by more than ``limit_tolerance``) or a non-finite one.

Cutting (the rule).  Samples are sorted by time.  An interval between two consecutive samples
*moves* when some joint's mean speed over it exceeds ``velocity_threshold`` (0.01 rad/s).
Moving intervals separated by less than ``min_rest`` (0.3 s) of non-moving ones form one
motion.  Its start is moved back to the last sample that still lies within ``rest_tolerance``
(1e-5 rad, every joint) of the position where the arm rested before it, and its end forward to
the first sample within ``rest_tolerance`` of where it comes to rest: a smooth start's first
steps are slower than any speed threshold.  (Raise ``rest_tolerance`` above the encoder noise
for a noisy recording.)  A motion whose excursion from its start stays below ``min_excursion``
(0.01 rad) is noise and ignored.  Each remaining motion is resampled by linear interpolation of
the positions at t_start + k DT, k = 0..79 (holding the last position after its end) and stored
as the per-step mean velocities (q_{k+1} - q_k) / DT, zero-padded: executed from HOME_POSE they
reproduce the recorded positions at every 0.1 s (up to the start's offset from home).
Within a valid bag, a motion is **skipped and counted** (printed, and in the metadata) when it
does not start within ``home_tolerance`` (0.02 rad, every joint) of HOME_POSE (e.g. the arm being
brought home), when it lasts longer than 7.9 s (79 steps), or when its resampled velocities
exceed the joint velocity limits.

The data set's goals are the executed end states' (x, y, yaw) (the task the demonstration
solved; the recording has no object pose), its end states those of kinematic execution.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
import logging
import os
from pathlib import Path
import sys
from typing import Any, Iterator

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from latent_policy_common import contracts
from latent_policy_common.dataset import Dataset, save_dataset
from yumi_sim_bridge import kinematics, urdf_model

LOG = logging.getLogger(__name__)
JOINT_STATE = 'sensor_msgs/msg/JointState'
JOINT_TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'
MSG_TYPES = (JOINT_STATE, JOINT_TRAJECTORY)
# The YuMi's other joints (left arm, grippers): present in a full robot's joint_states, ignored.
OTHER_YUMI_JOINTS = frozenset(
    [f'yumi_joint_{i}_l' for i in range(1, 8)]
    + ['gripper_r_joint', 'gripper_r_joint_m', 'gripper_l_joint', 'gripper_l_joint_m'])


class BagRefused(ValueError):
    """The bag as a whole does not fit the contract (the message says why)."""


@dataclass(frozen=True)
class ImportConfig:
    """Thresholds of the cutting rule (module docstring)."""

    velocity_threshold: float = 0.01  # rad/s, an interval moves above it (any joint)
    min_rest: float = 0.3  # s, shorter pauses do not end a motion
    rest_tolerance: float = 1e-5  # rad, a sample this close to the rest position is at rest
    min_excursion: float = 0.01  # rad, smaller motions are noise
    home_tolerance: float = 0.02  # rad, a demonstration starts this close to HOME_POSE
    limit_tolerance: float = 1e-6  # rad, positions beyond the limits by more are refused


@dataclass
class ImportResult:
    trajectories: np.ndarray  # (N, 7, 79) float32
    active_steps: np.ndarray  # (N,) int32
    start_times: np.ndarray   # (N,) s, bag time of each demonstration's start
    skipped: dict[str, int] = field(default_factory=dict)  # reason -> count
    samples: int = 0
    noise_motions: int = 0


# --- reading -----------------------------------------------------------------------------------
def _typestore_from(defs: dict[str, str]):
    store = get_typestore(Stores.EMPTY)
    types: dict = {}
    for name, text in defs.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def read_topic(path: str | os.PathLike, topic: str) -> tuple[str, Iterator[tuple[int, Any]]]:
    """(message type, iterator of (bag time ns, decoded message)) of ``topic``."""
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        return _read_mcap_file(path, topic)
    if not (path / 'metadata.yaml').is_file():
        raise BagRefused(f'{path} is neither a rosbag2 folder (no metadata.yaml) nor a .mcap file')
    reader = Reader(path)
    reader.open()
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        topics = sorted({c.topic for c in reader.connections})
        reader.close()
        raise BagRefused(f'topic {topic} is not in {path} (topics: {topics})')
    msgtype = conns[0].msgtype
    store = _typestore_from({c.msgtype: c.msgdef.data for c in conns})

    def gen() -> Iterator[tuple[int, Any]]:
        try:
            for conn, ts, data in reader.messages(connections=conns):
                yield ts, store.deserialize_cdr(data, conn.msgtype)
        finally:
            reader.close()
    return msgtype, gen()


def _read_mcap_file(path: Path, topic: str) -> tuple[str, Iterator[tuple[int, Any]]]:
    # deferred: optional dependency (mcap is in requirements.txt's test section; only a bare
    # .mcap file needs it, rosbag2 folders are read with rosbags)
    from mcap.reader import make_reader
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    if summary is None:
        raise BagRefused(f'{path}: MCAP file without a summary section (not closed?)')
    chans = [c for c in summary.channels.values() if c.topic == topic]
    if not chans:
        topics = sorted({c.topic for c in summary.channels.values()})
        raise BagRefused(f'topic {topic} is not in {path} (topics: {topics})')
    schema = summary.schemas[chans[0].schema_id]
    if schema.encoding != 'ros2msg' or chans[0].message_encoding != 'cdr':
        raise BagRefused(f'{path}: topic {topic} is {schema.encoding}/'
                         f'{chans[0].message_encoding}, not ros2msg/cdr')
    msgtype = schema.name if schema.name.count('/') == 2 else schema.name.replace('/', '/msg/')
    store = _typestore_from({msgtype: schema.data.decode()})

    def gen() -> Iterator[tuple[int, Any]]:
        with open(path, 'rb') as fh:
            for _s, _c, message in make_reader(fh).iter_messages(topics=[topic]):
                yield message.log_time, store.deserialize_cdr(message.data, msgtype)
    return msgtype, gen()


def _stamp(header, bag_ns: int) -> float:
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return (ns if ns > 0 else bag_ns) * 1e-9


def _order(names, where: str) -> np.ndarray:
    """Indices of contracts.JOINT_NAMES in ``names``; BagRefused on unknown / missing names."""
    names = list(names)
    unknown = [n for n in names if n not in contracts.JOINT_NAMES and n not in OTHER_YUMI_JOINTS]
    if unknown:
        raise BagRefused(f'{where}: unknown joint name(s) {unknown}; expected the YuMi right '
                         f'arm {list(contracts.JOINT_NAMES)}')
    missing = [n for n in contracts.JOINT_NAMES if n not in names]
    if missing:
        raise BagRefused(f'{where}: joint(s) {missing} missing (got {names})')
    return np.array([names.index(n) for n in contracts.JOINT_NAMES])


def samples_from_bag(path: str | os.PathLike, topic: str
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (M,) s, positions (M, 7) in contract order and piece (M,) of every sample on
    ``topic``: a JointState stream is one piece, each JointTrajectory message its own."""
    msgtype, messages = read_topic(path, topic)
    if msgtype not in MSG_TYPES:
        raise BagRefused(f'topic {topic} carries {msgtype}; expected one of {MSG_TYPES}')
    times: list[float] = []
    rows: list[np.ndarray] = []
    pieces: list[int] = []
    for i, (bag_ns, msg) in enumerate(messages):
        where = f'message {i} on {topic}'
        if msgtype == JOINT_STATE:
            idx = _order(msg.name, where)
            pos = np.asarray(msg.position, dtype=np.float64)
            if pos.shape != (len(msg.name),):
                raise BagRefused(f'{where}: {len(pos)} positions for {len(msg.name)} names')
            times.append(_stamp(msg.header, bag_ns))
            rows.append(pos[idx])
            pieces.append(0)
            continue
        idx = _order(msg.joint_names, where)
        t0 = _stamp(msg.header, bag_ns)
        q = np.asarray(contracts.HOME_POSE, dtype=np.float64).copy()
        prev = 0.0
        if msg.points and not len(msg.points[0].positions):
            times.append(t0)  # velocity-only: integrated from HOME_POSE
            rows.append(q.copy())
            pieces.append(i)
        for k, p in enumerate(msg.points):
            tf = int(p.time_from_start.sec) + int(p.time_from_start.nanosec) * 1e-9
            if len(p.positions):
                if len(p.positions) != len(msg.joint_names):
                    raise BagRefused(f'{where}, point {k}: {len(p.positions)} positions for '
                                     f'{len(msg.joint_names)} joints')
                q = np.asarray(p.positions, dtype=np.float64)[idx]
            elif len(p.velocities) == len(msg.joint_names):
                q = q + np.asarray(p.velocities, dtype=np.float64)[idx] * (tf - prev)
            else:
                raise BagRefused(f'{where}, point {k}: neither positions nor velocities for '
                                 f'every joint')
            prev = tf
            times.append(t0 + tf)
            rows.append(q.copy())
            pieces.append(i)
    if not rows:
        raise BagRefused(f'no messages on {topic}')
    return np.asarray(times), np.stack(rows), np.asarray(pieces)


def check_limits(q: np.ndarray, tol: float) -> None:
    """BagRefused when a position is not finite or lies beyond the joint limits by > tol."""
    if not np.all(np.isfinite(q)):
        raise BagRefused('positions contain NaN or inf')
    over = (q < contracts.JOINT_LOWER - tol) | (q > contracts.JOINT_UPPER + tol)
    if np.any(over):
        i, j = np.argwhere(over)[0]
        raise BagRefused(
            f'{int(over.any(axis=1).sum())} samples beyond the joint limits; first: sample '
            f'{int(i)}, {contracts.JOINT_NAMES[j]} = {q[i, j]:.4f} rad outside '
            f'[{contracts.JOINT_LOWER[j]:.4f}, {contracts.JOINT_UPPER[j]:.4f}]')


# --- cutting -----------------------------------------------------------------------------------
def motions(t: np.ndarray, q: np.ndarray, cfg: ImportConfig) -> list[tuple[int, int]]:
    """(start, end) sample indices of each motion (module docstring, the cutting rule)."""
    dt = np.diff(t)
    dq = np.abs(np.diff(q, axis=0)).max(axis=1)
    moving = dq > cfg.velocity_threshold * np.maximum(dt, 1e-12)
    runs: list[list[int]] = []  # [first moving interval, last moving interval]
    for i in np.flatnonzero(moving):
        if runs and t[i] - t[runs[-1][1] + 1] < cfg.min_rest:
            runs[-1][1] = int(i)
        else:
            runs.append([int(i), int(i)])
    out = []
    prev_end = 0
    for n, (a, b) in enumerate(runs):
        rest = q[prev_end]  # where the arm rested before (the sample ending the last motion)
        start = a  # back to the last sample still at that rest position
        while start > prev_end and np.abs(q[start] - rest).max() > cfg.rest_tolerance:
            start -= 1
        if np.abs(q[start] - rest).max() > cfg.rest_tolerance:
            start = a
        last = runs[n + 1][0] if n + 1 < len(runs) else len(t) - 1
        end = b + 1  # on to the first sample after which the arm no longer moves
        while end < last and np.abs(q[end + 1] - q[end]).max() > cfg.rest_tolerance:
            end += 1
        out.append((start, end))
        prev_end = end
    return out


def resample(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, int]:
    """(7, 79) per-step mean velocities of positions q(t) sampled at t[0] + k DT, and the steps
    covering the motion (ceil(duration / DT))."""
    steps = int(np.ceil((t[-1] - t[0]) / contracts.DT - 1e-6))
    grid = t[0] + np.arange(contracts.NUM_STEPS + 1) * contracts.DT
    qg = np.stack([np.interp(grid, t, q[:, j]) for j in range(contracts.NUM_JOINTS)], axis=1)
    return (np.diff(qg, axis=0) / contracts.DT).T, max(steps, 1)


def import_bag(path: str | os.PathLike, topic: str, config: ImportConfig | None = None
               ) -> ImportResult:
    """Demonstrations of a bag (module docstring).  Raises BagRefused for a bag that does not
    fit; skips (and counts) motions that are no demonstrations."""
    cfg = config or ImportConfig()
    t_all, q_all, piece = samples_from_bag(path, topic)
    check_limits(q_all, cfg.limit_tolerance)
    segments = []
    samples = 0
    for pc in np.unique(piece):
        sel = piece == pc
        order = np.argsort(t_all[sel], kind='stable')
        t, q = t_all[sel][order], q_all[sel][order]
        keep = np.concatenate([np.diff(t) > 0, [True]])  # one sample per time (the last)
        t, q = t[keep], q[keep]
        samples += len(t)
        segments += [(t[a:b + 1], q[a:b + 1]) for a, b in motions(t, q, cfg)]
    segments.sort(key=lambda seg: seg[0][0])
    trajs, steps, starts = [], [], []
    skipped = {'not_at_home': 0, 'too_long': 0, 'too_fast': 0}
    noise = 0
    for seg_t, seg_q in segments:
        if np.abs(seg_q - seg_q[0]).max() < cfg.min_excursion:
            noise += 1
            continue
        if np.abs(seg_q[0] - contracts.HOME_POSE).max() > cfg.home_tolerance:
            skipped['not_at_home'] += 1
            continue
        if seg_t[-1] - seg_t[0] > contracts.NUM_STEPS * contracts.DT + 1e-6:
            skipped['too_long'] += 1
            continue
        qdot, n = resample(seg_t, seg_q)
        if np.any(np.abs(qdot) > contracts.JOINT_VELOCITY_LIMIT[:, None]):
            skipped['too_fast'] += 1
            continue
        trajs.append(qdot)
        steps.append(n)
        starts.append(seg_t[0])
    traj = (np.stack(trajs).astype(contracts.TRAJECTORY_DTYPE) if trajs
            else np.zeros((0,) + contracts.TRAJECTORY_SHAPE, contracts.TRAJECTORY_DTYPE))
    return ImportResult(traj, np.asarray(steps, np.int32), np.asarray(starts), skipped,
                        samples=samples, noise_motions=noise)


def to_dataset(res: ImportResult, source: dict) -> Dataset:
    """The imported demonstrations as a data set (goals: the executed end states' x, y, yaw)."""
    kin = kinematics.ArmKinematics(urdf_model.right_arm_chain(urdf_model.generated_urdf()))
    ex = kinematics.execute_kinematic(kin, res.trajectories, check_table=True)
    goals = ex.end_states[:, list(contracts.METRIC_COMPONENT_INDICES)]
    inside = np.all((goals >= contracts.TASK_LOW) & (goals <= contracts.TASK_HIGH), axis=1)
    meta = {
        'kind': 'yumi_sim_bridge demonstrations imported from a bag',
        'planner_name': 'bag',
        'source': source,
        'skipped': res.skipped, 'noise_motions': res.noise_motions, 'samples': res.samples,
        'goals': 'executed end states (x, y, yaw): the bag has no object pose',
        'goals_inside_task_patch': int(inside.sum()),
        'item_status_nonzero': int(np.count_nonzero(ex.item_status)),
        'active_steps_range': [int(res.active_steps.min()), int(res.active_steps.max())],
        'start_times_s': [round(float(s), 6) for s in res.start_times],
    }
    return Dataset(trajectories=res.trajectories, goals=goals, end_states=ex.end_states,
                   active_steps=res.active_steps, metadata=meta)


def run_import(bag: str, topic: str, output: str, overwrite: bool = False,
               config: ImportConfig | None = None) -> int:
    """The CLI's --from-bag: 0 on success, 2 with the reason on stderr for a refused bag (or a
    bag without a single demonstration)."""
    cfg = config or ImportConfig()
    try:
        res = import_bag(bag, topic, cfg)
    except BagRefused as e:
        print(f'build_demonstrations: refused {bag}: {e}', file=sys.stderr)
        return 2
    skipped = ', '.join(f'{k} {v}' for k, v in res.skipped.items())
    print(f'{bag} {topic}: {res.samples} samples, {len(res.trajectories)} demonstrations, '
          f'skipped: {skipped} ({res.noise_motions} motions below {cfg.min_excursion} rad '
          'ignored as noise)')
    if not len(res.trajectories):
        print(f'build_demonstrations: refused {bag}: no demonstration starting at the home pose '
              f'on {topic}', file=sys.stderr)
        return 2
    ds = to_dataset(res, {'bag': str(bag), 'topic': topic, 'import': asdict(cfg)})
    path = save_dataset(output, ds, overwrite=overwrite)
    print(f'wrote {len(ds)} demonstrations to {path} (sha256 {ds.sha256[:12]}, active steps '
          f'{ds.metadata["active_steps_range"]})')
    return 0
