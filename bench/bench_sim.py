"""Benchmarks of yumi_sim_bridge's core, measured side by side in one run.

Prints: time to build the demonstration set; kinematic batch execution (trajectories/s) for N
trajectories with and without the table check, on 1 and 2 threads, and the ratio against a
pybullet per-trajectory loop doing the same work (integrate, resetJointState, getLinkState);
physics-mode episodes/s and its agreement with kinematic mode; reset + render images/s.

Run:  PYTHONPATH=ros2_ws/src/latent_policy_common:ros2_ws/src/yumi_sim_bridge \\
      .venv/bin/python bench/bench_sim.py [--n 100000] [--demos 15750]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from latent_policy_common import contracts
from yumi_sim_bridge import demonstrations, kinematics
from yumi_sim_bridge.simulator import YumiSim


def _timed(fn, repeat=1):
    best = float('inf')
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def pybullet_loop(sim: YumiSim, traj: np.ndarray) -> np.ndarray:
    """The per-trajectory baseline: numpy integration with clipping, then pybullet FK."""
    bc, robot, joints = sim._bc, sim.robot, sim.arm_joints
    out = np.empty((traj.shape[0], 3))
    for i in range(traj.shape[0]):
        q = contracts.HOME_POSE.copy()
        for t in range(contracts.NUM_STEPS):
            q = np.clip(q + traj[i, :, t] * contracts.DT, contracts.JOINT_LOWER,
                        contracts.JOINT_UPPER)
        for j, v in zip(joints, q):
            bc.resetJointState(robot, j, float(v))
        out[i] = bc.getLinkState(robot, sim.tcp_link, computeForwardKinematics=True)[4]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=100_000, help='kinematic batch size')
    parser.add_argument('--demos', type=int, default=demonstrations.DEFAULT_SIZE)
    parser.add_argument('--loop', type=int, default=500, help='pybullet loop trajectories')
    parser.add_argument('--physics', type=int, default=10, help='physics episodes')
    args = parser.parse_args()
    print(f'cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}')

    dt, ds = _timed(lambda: demonstrations.build_dataset(args.demos, seed=0))
    print(f'build {args.demos} demonstrations: {dt:.2f} s '
          f'(active steps {ds.metadata["active_steps_range"]}, max error '
          f'{ds.metadata["max_position_error_m"]:.1e} m / {ds.metadata["max_yaw_error_rad"]:.1e} '
          'rad)')

    rng = np.random.default_rng(0)
    clean = ds.trajectories[rng.integers(0, len(ds), args.n)]
    noisy = clean + rng.normal(0.0, 0.02, clean.shape).astype(np.float32)
    sim = YumiSim()
    kin = sim.kinematics
    for name, batch in (('demonstrations', clean), ('demos + N(0, 0.02) noise', noisy)):
        for threads in (1, 2):
            for check in (False, True):
                t, res = _timed(lambda: kinematics.execute_kinematic(
                    kin, batch, check_table=check, threads=threads), repeat=2)
                clipped = np.mean(res.item_status & 1 > 0)
                print(f'kinematic N={args.n} {name:26s} threads={threads} table_check={check!s:5}:'
                      f' {args.n / t:>9,.0f} traj/s ({t:.3f} s, {clipped:.0%} clipped)')

    m = min(args.loop, args.n)
    t_loop, pos = _timed(lambda: pybullet_loop(sim, clean[:m]))
    t_batch, res = _timed(lambda: kinematics.execute_kinematic(kin, clean, check_table=False),
                          repeat=2)
    err = np.abs(pos - res.end_states[:m, :3]).max()
    print(f'pybullet per-trajectory loop: {m / t_loop:,.0f} traj/s; batched (1 thread, same '
          f'work): {args.n / t_batch:,.0f} traj/s; ratio {args.n / t_batch / (m / t_loop):.0f}x '
          f'(max end-position difference {err:.1e} m)')

    k = args.physics
    t_phys, phys = _timed(lambda: sim.execute(ds.trajectories[:k], ds.goals[:k], mode='physics'))
    kin_res = sim.execute(ds.trajectories[:k], ds.goals[:k])
    dp = np.linalg.norm(phys.end_states[:, :3] - kin_res.end_states[:, :3], axis=1)
    dyaw = np.abs(contracts.wrap_angle(phys.end_states[:, 5] - kin_res.end_states[:, 5]))
    print(f'physics mode ({sim.physics_hz} Hz, gravity off): {k / t_phys:.1f} episodes/s; '
          f'vs kinematic on {k} demos: max {dp.max() * 1e3:.3f} mm, mean {dp.mean() * 1e3:.3f} '
          f'mm, yaw max {dyaw.max():.1e} rad')
    grav = YumiSim(gravity=True)
    t_g, phys_g = _timed(lambda: grav.execute(ds.trajectories[:k], ds.goals[:k], mode='physics'))
    dp_g = np.linalg.norm(phys_g.end_states[:, :3] - kin_res.end_states[:, :3], axis=1)
    print(f'physics mode, gravity on: {k / t_g:.1f} episodes/s; max {dp_g.max() * 1e3:.3f} mm')
    grav.close()

    for (w, h), count in (((128, 128), 200), ((640, 480), 20)):
        seeds = list(range(count))
        t, _ = _timed(lambda: sim.reset_batch(seeds, width=w, height=h), repeat=2)
        print(f'reset + render {w}x{h}: {count / t:.1f} images/s ({t / count * 1e3:.1f} ms each)')
    sim.close()


if __name__ == '__main__':
    main()
