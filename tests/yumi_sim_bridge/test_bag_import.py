"""build_demonstrations --from-bag (yumi_sim_bridge.bag_import): bags written with rosbags
(sqlite3 folder, bare .mcap, JointTrajectory) and one recorded from the yumi_sim node."""
from __future__ import annotations

from pathlib import Path
import shutil

import numpy as np
import pytest

from latent_policy_common import contracts
from latent_policy_common.dataset import load_dataset
from yumi_sim_bridge import bag_import, demonstrations, kinematics

HOME = np.asarray(contracts.HOME_POSE, dtype=np.float64)


@pytest.fixture(scope='module')
def known():
    """Two known demonstrations (planner v1) and their 0.1 s joint paths q_0..q_79."""
    ds = demonstrations.build_dataset(2, seed=11)
    return ds.trajectories, kinematics.joint_paths(ds.trajectories)


def _store():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _joint_state(store, t: float, q, names=contracts.JOINT_NAMES):
    T = store.types
    sec = int(np.floor(t))
    header = T['std_msgs/msg/Header'](
        stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=int(round((t - sec) * 1e9))),
        frame_id='')
    q = np.asarray(q, dtype=np.float64)
    return T['sensor_msgs/msg/JointState'](
        header=header, name=list(names), position=q, velocity=np.zeros(0),
        effort=np.zeros(0))


def _session(paths: np.ndarray, t0: float = 100.0, too_long: bool = False):
    """(t, q) samples of a teaching session: rest at home, each demonstration at 10 Hz (its
    path q_0..q_79 holds still after the motion), then the arm brought back home by hand over
    2 s (a motion that does not start at home), rest at home again."""
    samples = []
    t = t0
    for path in paths:
        for _ in range(3):
            samples.append((t, HOME))
            t += 0.25
        for k, q in enumerate(path):
            samples.append((t + 0.1 * k, q))
        t += 0.1 * len(path) + 0.5
        for k in range(1, 21):  # back home, linearly
            a = k / 20
            samples.append((t + 0.1 * k, (1 - a) * path[-1] + a * HOME))
        t += 2.5
    if too_long:  # a slow 9 s motion from home (0.022 rad/s), then back home in 1 s
        samples.append((t, HOME))
        for k in range(1, 91):
            samples.append((t + 0.1 * k, HOME + 0.2 * k / 90))
        samples.append((t + 9.4, HOME + 0.2))  # 0.4 s at rest
        t += 9.5
        for k in range(1, 11):
            samples.append((t + 0.1 * k, HOME + 0.2 * (1 - k / 10)))
        t += 1.5
    samples.append((t, HOME))
    return samples


def _write_bag(path: Path, samples, storage: str = 'mcap', names=contracts.JOINT_NAMES,
               topic: str = '/joint_states') -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = _store()
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conn = w.add_connection(topic, 'sensor_msgs/msg/JointState', typestore=store)
        for t, q in samples:
            msg = _joint_state(store, t, q, names)
            w.write(conn, int(t * 1e9), store.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    return path


def _check_known(out: Path, traj: np.ndarray, tol: float):
    ds = load_dataset(out)
    assert len(ds) == len(traj)
    err = np.abs(ds.trajectories.astype(np.float64) - traj.astype(np.float64)).max()
    assert err <= tol, err
    assert ds.metadata['skipped']['not_at_home'] == len(traj)
    return ds


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap', 'bare_mcap'])
def test_import_reproduces_known_demonstrations(tmp_path, known, storage, capsys):
    traj, paths = known
    bag = _write_bag(tmp_path / 'bag', _session(paths), 'sqlite3' if storage == 'sqlite3'
                     else 'mcap')
    if storage == 'bare_mcap':  # one .mcap file, as Foxglove writes it
        (f,) = bag.glob('*.mcap')
        bag = Path(shutil.move(f, tmp_path / 'session.mcap'))
        shutil.rmtree(tmp_path / 'bag')
    out = tmp_path / 'ds'
    rc = demonstrations.main(['--from-bag', str(bag), '--topic', '/joint_states',
                              '--output', str(out)])
    assert rc == 0
    ds = _check_known(out, traj, 1e-5)  # exact timing: float32 rounding only
    np.testing.assert_array_equal(ds.active_steps, [np.flatnonzero(np.any(x != 0, 0))[-1] + 1
                                                    for x in traj])
    assert 'not_at_home 2' in capsys.readouterr().out  # the two returns home, skipped


def test_too_long_motion_is_skipped_and_counted(tmp_path, known):
    traj, paths = known
    bag = _write_bag(tmp_path / 'bag', _session(paths[:1], too_long=True))
    res = bag_import.import_bag(bag, '/joint_states')
    assert len(res.trajectories) == 1 and res.skipped['too_long'] == 1
    assert res.skipped['not_at_home'] == 2


def test_velocity_only_joint_trajectories_import(tmp_path, known):
    """The project's controller messages (79 points of velocities at 0.1 s), one per
    demonstration, 10 s apart: integrated from HOME_POSE and cut back into the same ones."""
    from rosbags.rosbag2 import Writer
    traj, _ = known
    store = _store()
    T = store.types
    with Writer(tmp_path / 'bag', version=9) as w:
        conn = w.add_connection('/ctrl', 'trajectory_msgs/msg/JointTrajectory', typestore=store)
        for i, x in enumerate(traj):
            t = 50 + 10 * i
            pts = [T['trajectory_msgs/msg/JointTrajectoryPoint'](
                positions=np.zeros(0), velocities=x[:, k].astype(np.float64),
                accelerations=np.zeros(0), effort=np.zeros(0),
                time_from_start=T['builtin_interfaces/msg/Duration'](
                    sec=(k + 1) // 10, nanosec=((k + 1) % 10) * 100_000_000))
                for k in range(79)]
            msg = T['trajectory_msgs/msg/JointTrajectory'](
                header=T['std_msgs/msg/Header'](
                    stamp=T['builtin_interfaces/msg/Time'](sec=t, nanosec=0), frame_id=''),
                joint_names=list(contracts.JOINT_NAMES), points=pts)
            w.write(conn, t * 10 ** 9,
                    store.serialize_cdr(msg, 'trajectory_msgs/msg/JointTrajectory'))
    res = bag_import.import_bag(tmp_path / 'bag', '/ctrl')
    assert len(res.trajectories) == 2
    np.testing.assert_allclose(res.trajectories, traj, atol=1e-5)


@pytest.mark.parametrize('case', ['unknown', 'missing', 'limits', 'topic'])
def test_bad_bags_are_refused_with_the_reason(tmp_path, known, case, capsys):
    _, paths = known
    samples = _session(paths[:1])
    names = list(contracts.JOINT_NAMES)
    topic = '/joint_states'
    if case == 'unknown':
        names[3] = 'elbow_joint'
    elif case == 'missing':
        names = names[:6]
        samples = [(t, q[:6]) for t, q in samples]
    elif case == 'limits':
        q = HOME.copy()
        q[5] = contracts.JOINT_LOWER[5] - 0.01
        samples.insert(2, (samples[1][0] + 0.01, q))
    elif case == 'topic':
        topic = '/other'
    bag = _write_bag(tmp_path / 'bag', samples, names=names, topic=topic)
    out = tmp_path / 'ds'
    rc = demonstrations.main(['--from-bag', str(bag), '--topic', '/joint_states',
                              '--output', str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists()
    assert {'unknown': "unknown joint name(s) ['elbow_joint']",
            'missing': "joint(s) ['yumi_joint_6_r'] missing",
            'limits': 'yumi_joint_5_r = -1.5459 rad outside',
            'topic': 'topic /joint_states is not in'}[case] in err


def test_left_arm_and_gripper_joints_are_ignored(tmp_path, known):
    traj, paths = known
    names = list(contracts.JOINT_NAMES) + ['yumi_joint_1_l', 'gripper_r_joint']
    samples = [(t, np.concatenate([q, [0.3, 0.01]])) for t, q in _session(paths[:1])]
    res = bag_import.import_bag(_write_bag(tmp_path / 'bag', samples, names=names),
                                '/joint_states')
    np.testing.assert_allclose(res.trajectories, traj[:1], atol=1e-5)


def test_bag_recorded_from_the_simulator(launch, ros_client, tmp_path, known):
    """The yumi_sim node executes two known demonstrations as motions (joint_states at every
    0.1 s step, in real time), with a scene reset (the arm back home) between them, while the
    project's bag_recorder records joint_states; the import gives them back."""
    from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene
    traj, _ = known
    bag = tmp_path / 'bag'
    rec = launch('latent_policy_commander', 'bag_recorder',
                 params={'bag_path': str(bag), 'topics': ['/s/joint_states'],
                         'split_seconds': 1.0}, namespace='/s')
    sim = launch('yumi_sim_bridge', 'yumi_sim', params={'joint_state_rate': 5.0},
                 namespace='/s')
    node = ros_client.node
    exe = node.create_client(ExecuteTrajectories, '/s/execute_trajectories')
    reset = node.create_client(ResetScene, '/s/reset_scene')
    ros_client.wait_for_service(exe, 60.0, proc=sim)
    ros_client.wait_for_service(reset, 60.0, proc=sim)
    assert ros_client.spin_until(lambda: node.count_subscribers('/s/joint_states') >= 1, 30.0)
    ros_client.spin_until(lambda: False, 1.5)  # the recorder is matched; rest at home
    for i, x in enumerate(traj):
        if i:
            assert ros_client.call(reset, ResetScene.Request(seed=1)).status == 0
            ros_client.spin_until(lambda: False, 1.0)  # rest at home after the reset
        req = ExecuteTrajectories.Request(num_trajectories=1, num_joints=7, num_steps=79,
                                          trajectories=x.ravel().tolist(), as_motion=True)
        assert ros_client.call(exe, req, timeout=30.0).status == 0
    ros_client.spin_until(lambda: False, 1.0)
    assert rec.stop() == 0, rec.output()
    res = bag_import.import_bag(bag, '/s/joint_states')
    assert len(res.trajectories) == 2, (res.samples, res.skipped, res.start_times)
    err = np.abs(res.trajectories.astype(np.float64) - traj).max()
    # the node stamps each sample when it publishes it: its sleep's jitter is the error
    assert err <= 0.05, err
    assert res.skipped['not_at_home'] == 1  # the reset's jump home
    ends = kinematics.joint_paths(res.trajectories)[:, -1]
    np.testing.assert_allclose(ends, kinematics.joint_paths(traj)[:, -1], atol=2e-3)
