"""Batched kinematics of yumi_sim_bridge against pybullet and against reference loops."""
from __future__ import annotations

import numpy as np
import pybullet
from pybullet_utils import bullet_client
import pytest

from latent_policy_common import contracts
from yumi_sim_bridge import kinematics, urdf_model


@pytest.fixture(scope='module')
def kin():
    return kinematics.ArmKinematics(urdf_model.right_arm_chain(urdf_model.generated_urdf()))


def _random_velocities(n, scale, seed):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, scale, (n,) + contracts.TRAJECTORY_SHAPE).astype(np.float32)


def test_generated_urdf_has_tcp_link_and_leaves_site_packages_alone(tmp_path):
    path = urdf_model.generated_urdf(tmp_path)
    assert path.is_file() and tmp_path in path.parents
    again = urdf_model.generated_urdf(tmp_path)
    assert again == path  # keyed by content: written once
    text = path.read_text()
    assert f'name="{urdf_model.TCP_LINK}"' in text and 'package://' not in text
    assert '<collision' not in text


def test_fk_matches_pybullet_get_link_state(kin):
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        robot = client.loadURDF(str(urdf_model.generated_urdf()), useFixedBase=True)
        joints, links = {}, {}
        for i in range(client.getNumJoints(robot)):
            info = client.getJointInfo(robot, i)
            joints[info[1].decode()] = i
            links[info[12].decode()] = i
        rng = np.random.default_rng(0)
        qs = rng.uniform(contracts.JOINT_LOWER, contracts.JOINT_UPPER, (100, 7))
        qs[0] = contracts.HOME_POSE
        tcp = kin.fk(qs)
        for q, t in zip(qs, tcp):
            for name, v in zip(contracts.JOINT_NAMES, q):
                client.resetJointState(robot, joints[name], float(v))
            state = client.getLinkState(robot, links[urdf_model.TCP_LINK],
                                        computeForwardKinematics=True)
            pos = np.array(state[4])
            rot = np.array(client.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            assert np.abs(pos - t[:, 3]).max() < 1e-6
            d = rot.T @ t[:, :3]
            angle = np.linalg.norm([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / 2
            assert angle < 1e-5
    finally:
        client.disconnect()


def test_end_state_convention(kin):
    home = kin.end_states(contracts.HOME_POSE[None])[0]
    # the ready pose: TCP at (0.325, -0.15, 0.20) pointing down, yaw 0 (shared/notes/yumi.md)
    np.testing.assert_allclose(home[:3], [0.325, -0.15, 0.20], atol=1e-3)
    np.testing.assert_allclose(home[3:], 0.0, atol=2e-3)
    rng = np.random.default_rng(1)
    rpy = rng.uniform(-1.0, 1.0, (50, 3))
    back = kinematics.end_state_from_transform(np.zeros((50, 3)),
                                               kinematics.rotation_from_end_state(rpy))
    np.testing.assert_allclose(back[:, 3:], rpy, atol=1e-12)
    yaw = rng.uniform(-3.0, 3.0, 50)
    down = kinematics.end_state_from_transform(np.zeros((50, 3)), kinematics.grasp_rotation(yaw))
    np.testing.assert_allclose(down[:, 3:5], 0.0, atol=1e-12)
    np.testing.assert_allclose(down[:, 5], yaw, atol=1e-12)
    assert np.allclose(kinematics.grasp_rotation(np.array([0.0]))[0][:, 2], [0, 0, -1])


def test_tcp_height_equals_fk(kin):
    qs = np.random.default_rng(2).uniform(contracts.JOINT_LOWER, contracts.JOINT_UPPER, (64, 7))
    np.testing.assert_allclose(kin.tcp_height(qs), kin.fk(qs)[:, 2, 3], atol=1e-12)


@pytest.mark.parametrize('scale', [0.0, 0.05, 0.5])
def test_fast_integration_equals_sequential_reference(kin, scale):
    traj = _random_velocities(300, scale, 3)
    res = kinematics.execute_kinematic(kin, traj)
    # reference: the contract's loop, one trajectory at a time
    lo, hi = contracts.JOINT_LOWER, contracts.JOINT_UPPER
    for i in range(0, 300, 37):
        q = contracts.HOME_POSE.copy()
        clipped, below = False, False
        for t in range(contracts.NUM_STEPS):
            raw = q + traj[i, :, t].astype(np.float64) * contracts.DT
            q = np.clip(raw, lo, hi)
            clipped |= bool(np.any(q != raw))
            below |= bool(kin.tcp_height(q) < contracts.TABLE_TOP_Z)
        np.testing.assert_allclose(res.final_positions[i], q, atol=1e-12)
        assert bool(res.item_status[i] & kinematics.STATUS_JOINT_LIMIT) == clipped
        assert bool(res.item_status[i] & kinematics.STATUS_BELOW_TABLE) == below
    np.testing.assert_allclose(res.end_states, kin.end_states(res.final_positions))
    if scale == 0.0:
        assert not res.item_status.any()
        np.testing.assert_allclose(res.final_positions, np.broadcast_to(contracts.HOME_POSE,
                                                                        (300, 7)))


def test_status_flags_match_exhaustive_check(kin):
    from yumi_sim_bridge.demonstrations import DemonstrationPlanner, sample_goals
    demos, _, _ = DemonstrationPlanner(kin).plan(sample_goals(200, 4))
    # demonstrations stretched by 0.8..1.6 and perturbed: some overshoot into the table
    gain = np.linspace(0.8, 1.6, 200, dtype=np.float32)[:, None, None]
    traj = np.concatenate([demos * gain + _random_velocities(200, 0.05, 4),
                           _random_velocities(200, 0.5, 5)])
    res = kinematics.execute_kinematic(kin, traj)
    paths = kinematics.joint_paths(traj)
    below = (kin.tcp_height(paths) < contracts.TABLE_TOP_Z).any(axis=1)
    assert below.any() and (~below).any()  # the test exercises both outcomes
    np.testing.assert_array_equal(res.item_status & 2 > 0, below)
    lo_hit = (paths <= contracts.JOINT_LOWER).any(axis=(1, 2))
    hi_hit = (paths >= contracts.JOINT_UPPER).any(axis=(1, 2))
    assert np.all(res.item_status[lo_hit | hi_hit] & 1)
    assert np.all(paths >= contracts.JOINT_LOWER) and np.all(paths <= contracts.JOINT_UPPER)


def test_threads_and_chunks_do_not_change_results(kin):
    traj = _random_velocities(2 * kinematics._BLOCK + 700, 0.1, 5)  # three thread-pool blocks
    a = kinematics.execute_kinematic(kin, traj, threads=1)
    b = kinematics.execute_kinematic(kin, traj, threads=2)
    np.testing.assert_array_equal(a.end_states, b.end_states)
    np.testing.assert_array_equal(a.item_status, b.item_status)
    assert len(np.unique(a.item_status)) > 1
    for i in (700, kinematics._BLOCK + 3, 2 * kinematics._BLOCK + 699):
        c = kinematics.execute_kinematic(kin, traj[i:i + 1])
        np.testing.assert_array_equal(c.end_states[0], a.end_states[i])
        np.testing.assert_array_equal(c.item_status[0], a.item_status[i])


def test_joint_path_is_the_executed_path(kin):
    traj = _random_velocities(1, 0.2, 6)[0]
    path = kinematics.joint_path(traj)
    assert path.shape == (80, 7)
    np.testing.assert_array_equal(path[0], contracts.HOME_POSE)
    res = kinematics.execute_kinematic(kin, traj)
    np.testing.assert_array_equal(path[-1], res.final_positions[0])


@pytest.mark.parametrize('bad', [
    np.zeros((7, 78), np.float32), np.zeros((2, 79, 7), np.float32),
    np.zeros((0, 7, 79), np.float32), np.full((1, 7, 79), np.nan, np.float32)])
def test_bad_trajectories_raise_value_error(kin, bad):
    with pytest.raises(ValueError):
        kinematics.execute_kinematic(kin, bad)
    with pytest.raises(ValueError):
        kinematics.joint_path(bad)


def test_ik_reaches_grasp_poses(kin):
    rng = np.random.default_rng(7)
    goals = rng.uniform(contracts.TASK_LOW, contracts.TASK_HIGH, (20, 3))
    pos = np.c_[goals[:, :2], np.full(20, contracts.GRASP_HEIGHT)]
    q = np.broadcast_to(contracts.HOME_POSE, (20, 7)).copy()
    for a in np.linspace(0.1, 1.0, 10):  # stepwise, as the planner does
        home = kin.end_states(contracts.HOME_POSE[None])[0]
        q, res = kin.solve_ik(q, home[:3] + a * (pos - home[:3]),
                              kinematics.grasp_rotation(a * goals[:, 2]), iterations=20)
    es = kin.end_states(q)
    np.testing.assert_allclose(es[:, :3], pos, atol=1e-8)
    np.testing.assert_allclose(es[:, 5], goals[:, 2], atol=1e-8)


@pytest.mark.parametrize('value', [np.nan, np.inf, -np.inf])
def test_non_finite_value_anywhere_in_a_batch_raises(kin, value):
    traj = _random_velocities(kinematics._BLOCK + 700, 0.05, 8)
    traj[kinematics._BLOCK + 650, 3, 40] = value  # in the second block, mid-trajectory
    with pytest.raises(ValueError, match=rf'NaN or inf \(trajectory {kinematics._BLOCK + 650}\)'):
        kinematics.execute_kinematic(kin, traj, threads=2)


def test_compiled_heights_are_within_the_tolerance_of_numpy(kin):
    # the compiled table check decides by its own float64 FK (libm cos/sin) unless within
    # _HEIGHT_TOL of the table: its error against numpy's float64 heights must stay far inside
    # that tolerance over (and beyond) the joint range.
    rng = np.random.default_rng(9)
    span = contracts.JOINT_UPPER - contracts.JOINT_LOWER
    qs = rng.uniform(contracts.JOINT_LOWER - 0.1 * span, contracts.JOINT_UPPER + 0.1 * span,
                     (20_000, 7))
    exact = kin.tcp_height(qs)
    compiled = np.array([kinematics._height(qs, i, kin._height_chain) for i in range(len(qs))])
    assert np.abs(compiled - exact).max() < kinematics._HEIGHT_TOL / 1000
    # the float32 first pass (_classify) against the float32 tolerance
    q32, chain32 = qs.astype(np.float32), kin._height_chain.astype(np.float32)
    fast = np.array([kinematics._height(q32, i, chain32) for i in range(len(qs))])
    err = np.abs(fast - exact).max()
    assert 1e-9 < err < kinematics._F32_HEIGHT_TOL / 10  # float32 arithmetic, well inside


def test_tcp_moves_at_most_the_travel_bound(kin):
    # The certificate of _below_table: moving joint j by dq moves the TCP by at most
    # reach_j |dq| (reach from the link offsets), so a path's TCP displacement is bounded by its
    # travel sum_t sum_j reach_j |dq_t,j|; checked on large random steps, where the bound is
    # closest to tight for single-joint moves.
    rng = np.random.default_rng(31)
    span = contracts.JOINT_UPPER - contracts.JOINT_LOWER
    q = rng.uniform(contracts.JOINT_LOWER, contracts.JOINT_UPPER, (20_000, 7))
    dq = rng.normal(0.0, 0.3, q.shape) * (rng.random(q.shape) < 0.4)
    dq[:5000] = 0.0
    dq[np.arange(5000), rng.integers(0, 7, 5000)] = rng.uniform(-1, 1, 5000) * span.max()
    moved = np.linalg.norm(kin.fk(q + dq)[:, :, 3] - kin.fk(q)[:, :, 3], axis=1)
    bound = np.abs(dq) @ kin.reach
    assert np.all(moved <= bound + 1e-12)
    assert np.max(moved[:5000] / np.maximum(bound[:5000], 1e-12)) > 0.9  # not a vacuous bound


def _reference_execution(kin, traj, table_z=contracts.TABLE_TOP_Z):
    """The contract, step by step (vectorised over items only): final q, status bits."""
    q = np.broadcast_to(contracts.HOME_POSE, (traj.shape[0], 7)).copy()
    status = np.zeros(traj.shape[0], dtype=np.uint8)
    for t in range(contracts.NUM_STEPS):
        raw = q + traj[:, :, t].astype(np.float64) * contracts.DT
        q = np.clip(raw, contracts.JOINT_LOWER, contracts.JOINT_UPPER)
        status[np.any(q != raw, axis=1)] |= kinematics.STATUS_JOINT_LIMIT
        status[kin.tcp_height(q) < table_z] |= kinematics.STATUS_BELOW_TABLE
    return q, status


def test_mixed_batch_equals_reference_loop(kin):
    # demonstrations (neither bit), noisy ones near the table, stretched and perturbed ones
    # (dip below the table, clip, or both) and random velocities, shuffled together
    from yumi_sim_bridge.demonstrations import DemonstrationPlanner, sample_goals
    demos, _, _ = DemonstrationPlanner(kin).plan(sample_goals(300, 11))
    gain = np.linspace(0.9, 2.5, 300, dtype=np.float32)[:, None, None]
    traj = np.concatenate([demos, demos + _random_velocities(300, 0.05, 12),
                           demos * gain + _random_velocities(300, 0.5, 13),
                           _random_velocities(300, 0.4, 14)])
    traj = traj[np.random.default_rng(15).permutation(traj.shape[0])]
    res = kinematics.execute_kinematic(kin, traj)
    q, status = _reference_execution(kin, traj)
    for bits in (0, 1, 2, 3):  # every outcome occurs
        assert np.any(status == bits)
    np.testing.assert_array_equal(res.item_status, status)
    np.testing.assert_allclose(res.final_positions, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.end_states, kin.end_states(q), rtol=0, atol=1e-12)


def test_table_check_is_exact_at_the_height_tolerance(kin):
    # table heights placed on, within and just outside _HEIGHT_TOL of heights the paths actually
    # reach: numpy's float64 height decides those within it, as the exhaustive check does
    traj = _random_velocities(400, 0.1, 15)
    heights = kin.tcp_height(kinematics.joint_paths(traj))  # (400, 80)
    lowest = heights.min(axis=1)
    for table_z in (np.median(lowest), np.quantile(lowest, 0.3)):
        # float64 decides within _F32_HEIGHT_TOL of the table, numpy within _HEIGHT_TOL
        for offset in (0.0, 1e-12, -1e-12, 2e-9, -2e-9, 3e-7, -3e-7, 5e-5, -5e-5, 2e-4, -2e-4):
            z = float(table_z + offset)
            res = kinematics.execute_kinematic(kin, traj, table_z=z)
            expected = (heights < z).any(axis=1)
            assert expected.any() and (~expected).any()
            np.testing.assert_array_equal(res.item_status & 2 > 0, expected)


def test_travelled_joint_angles_are_the_sums_of_the_steps():
    # The certificate's other half: how far each joint can have turned from q_0 to q_k, over
    # velocities across ten orders of magnitude, zeros and float32 extremes (the rounding of
    # these float64 sums is what _below_table's inflation covers: < 1e-12 relative here).
    rng = np.random.default_rng(31)
    traj = _random_velocities(60, 0.5, 32) * np.float32(10.0) ** rng.integers(
        -6, 4, (60, 1, 1)).astype(np.float32)
    traj[:5] = 0.0
    traj[5:10] = np.float32(3e4) * np.sign(traj[5:10])
    moved = np.empty((contracts.NUM_STEPS + 1, 7))
    for b in range(60):
        kinematics._travelled(traj, b, contracts.DT, moved)
        steps = np.abs(traj[b].T.astype(np.float64) * contracts.DT)  # (79, 7)
        exact = np.r_[np.zeros((1, 7)), np.cumsum(steps, axis=0)]
        np.testing.assert_allclose(moved, exact, rtol=1e-12, atol=0)


def test_dips_below_the_table_between_checkpoints_are_found(kin):
    # Adversarial paths for the certificate of _below_table: zig-zag velocities (sign flips every
    # step) make the TCP height oscillate, so the lowest point lies strictly between points of
    # a coarse grid (every 4th step); table heights put between that lowest point and the lowest
    # grid point, and on the lowest point itself (strict <: not below).
    rng = np.random.default_rng(21)
    zig = np.where(np.arange(contracts.NUM_STEPS) % 2, 1.0, -1.0).astype(np.float32)
    traj = _random_velocities(600, 0.05, 22) + rng.uniform(0.2, 1.5, (600, 7, 1)).astype(
        np.float32) * zig
    heights = kin.tcp_height(kinematics.joint_paths(traj))  # (600, 80): q_0..q_79
    ck = heights[:, np.r_[0:80:4, 79]].min(axis=1)
    low = heights.min(axis=1)
    between = low < ck
    assert between.sum() > 100
    for z in (np.quantile(low[between], 0.5), float(np.median(low[between]) + 1e-9),
              float(np.median((low + ck)[between] / 2)), float(np.sort(low[between])[40])):
        res = kinematics.execute_kinematic(kin, traj, table_z=float(z), threads=2)
        expected = (heights < z).any(axis=1)
        only_between = expected & (ck >= z)  # below the table only between checkpoints
        assert only_between.any() and (~expected).any()
        np.testing.assert_array_equal(res.item_status & 2 > 0, expected)


