"""Demonstration planner and data set (paper Section 6.1: 15750 picking demonstrations).

For each goal z = (x, y, yaw) drawn uniformly from the task patch:

1. IK: batched damped least squares along a chain of IK_WAYPOINTS poses from the home TCP pose
   to the grasp pose (position and yaw interpolated linearly, tool pointing down), each solve
   starting from the previous answer, so every demonstration stays in the solution family of
   contracts.HOME_POSE (joints 4 and 6 span more than 360 deg and admit several).
2. A minimum-jerk joint-space profile q(t) = q_0 + (q_goal - q_0) s(t / T),
   s(u) = 10u^3 - 15u^4 + 6u^5, with duration T growing with the Cartesian distance and yaw
   change, at least long enough that the peak joint speed 1.875 |dq| / T stays below
   VELOCITY_FRACTION of the limit; T is rounded up to whole 0.1 s steps (<= 79).
3. Sampling at 10 Hz as the per-step mean velocity qdot_t = (q(t+1) - q(t)) / DT, zero-padded
   to 79 steps, so that the kinematic execution q_{t+1} = q_t + qdot_t DT from HOME_POSE
   (kinematics.execute_kinematic) reproduces q(t) at every step and ends at q_goal.

The stored end states are those of executing the stored float32 trajectories kinematically; the
build fails unless every one lies within 2 mm and 0.01 rad of its grasp pose, never clips a
joint and never takes the TCP below the table top.  Seeded: one seed gives one data set.

This is planner 'v1' (the default, the data of results/study); planner 'human'
(:mod:`yumi_sim_bridge.human_planner`) adds the variation a person's demonstrations have.

CLI: ``build_demonstrations --output DIR [--size 15750] [--seed 0] [--planner v1|human]
[--structure] [--overwrite]``; ``build_demonstrations --from-bag BAG --topic T --output DIR``
imports recorded demonstrations (:mod:`yumi_sim_bridge.bag_import`).
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
import logging
from pathlib import Path
import sys
import time

import numpy as np
from tqdm import tqdm

from latent_policy_common import contracts
from latent_policy_common.dataset import Dataset, save_dataset
from latent_policy_common.files import package_versions
from yumi_sim_bridge import bag_import, kinematics, reward, urdf_model

LOG = logging.getLogger(__name__)
DEFAULT_SIZE = 15750  # the paper's data set size


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the demonstration planner (stored in the data set's metadata)."""

    ik_waypoints: int = 10          # poses on the chain from home to the grasp pose
    ik_iterations: int = 6          # DLS iterations per intermediate waypoint
    ik_final_iterations: int = 100  # DLS iterations (at most) on the grasp pose itself
    ik_damping: float = 1e-3        # DLS damping lambda
    ik_tolerance: float = 1e-10     # final IK residual (m and rad)
    joint_margin: float = 0.05      # rad, IK keeps this far inside the position limits
    base_duration: float = 1.5      # s, duration of the motion before distance terms
    seconds_per_metre: float = 10.0  # s per m of TCP travel
    seconds_per_radian: float = 0.5  # s per rad of yaw change
    velocity_fraction: float = 0.5  # peak joint speed <= this fraction of the limit
    position_tolerance: float = 2e-3  # m, acceptance of the executed end state
    yaw_tolerance: float = 0.01     # rad, acceptance of the executed end state
    chunk: int = 2048               # goals planned together


def sample_goals(size: int, seed: int) -> np.ndarray:
    """(size, 3) goals (x, y, yaw), uniform on the task patch, from ``seed``."""
    if size < 1:
        raise ValueError(f'size must be a positive integer; got {size}')
    if seed < 0:
        raise ValueError(f'seed must be non-negative; got {seed}')
    rng = np.random.default_rng(seed)
    return rng.uniform(contracts.TASK_LOW, contracts.TASK_HIGH, size=(size, 3))


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1] (Flash and Hogan's minimum-jerk profile)."""
    return u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))


class DemonstrationPlanner:
    """Plans demonstrations for batches of goals (module docstring)."""

    def __init__(self, kin: kinematics.ArmKinematics | None = None,
                 config: PlannerConfig | None = None):
        if kin is None:
            kin = kinematics.ArmKinematics(urdf_model.right_arm_chain(urdf_model.generated_urdf()))
        self.kin = kin
        self.config = config or PlannerConfig()
        self.q_home = np.asarray(contracts.HOME_POSE, dtype=np.float64)
        home = kin.end_states(self.q_home[None])[0]
        self.home_position = home[:3]
        self.home_yaw = home[5]

    def solve_poses(self, positions: np.ndarray, yaws: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Stepwise DLS IK from HOME_POSE to TCP poses pointing down: (q (N, 7), residual (N,)).

        The chain of ``ik_waypoints`` poses interpolates position and yaw linearly from the home
        TCP pose, each solve starting from the previous answer (module docstring, step 1).
        """
        cfg = self.config
        q = np.broadcast_to(self.q_home, (positions.shape[0], contracts.NUM_JOINTS)).copy()
        residual = np.full(positions.shape[0], np.inf)
        for k in range(1, cfg.ik_waypoints + 1):
            a = k / cfg.ik_waypoints
            pos = self.home_position + a * (positions - self.home_position)
            yaw = self.home_yaw + a * (yaws - self.home_yaw)
            last = k == cfg.ik_waypoints
            q, residual = self.kin.solve_ik(
                q, pos, kinematics.grasp_rotation(yaw),
                iterations=cfg.ik_final_iterations if last else cfg.ik_iterations,
                damping=cfg.ik_damping, tol=cfg.ik_tolerance if last else 0.0,
                margin=cfg.joint_margin)
        return q, residual

    def solve_goals(self, goals: np.ndarray) -> np.ndarray:
        """Joint configurations (N, 7) reaching each goal's grasp pose, by stepwise DLS IK."""
        goals = reward.check_task_states(goals)
        target = reward.grasp_pose(goals)
        q, residual = self.solve_poses(target[:, :3], target[:, 5])
        bad = residual > 1e-8
        if np.any(bad):
            raise RuntimeError(f'IK failed for {int(bad.sum())} of {goals.shape[0]} goals '
                               f'(worst residual {residual.max():.3g}); first: '
                               f'{goals[np.argmax(bad)].tolist()}')
        return q

    def durations(self, goals: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        """Active steps per demonstration: distance-based duration, velocity-limited, <= 79."""
        steps = self._raw_steps(goals, q_goal)
        if np.any(steps > contracts.NUM_STEPS):
            raise RuntimeError(f'{int((steps > contracts.NUM_STEPS).sum())} demonstrations need '
                               f'more than {contracts.NUM_STEPS} steps; lower the duration terms')
        return np.maximum(steps, 1)

    def _raw_steps(self, goals: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        """Steps of the distance-based, velocity-limited duration, not yet checked."""
        cfg = self.config
        target = reward.grasp_pose(goals)
        travel = np.linalg.norm(target[:, :3] - self.home_position, axis=1)
        turn = np.abs(target[:, 5] - self.home_yaw)
        t_dist = cfg.base_duration + cfg.seconds_per_metre * travel + cfg.seconds_per_radian * turn
        dq = np.abs(q_goal - self.q_home)
        t_vel = 1.875 * np.max(dq / (cfg.velocity_fraction * contracts.JOINT_VELOCITY_LIMIT),
                               axis=1)
        return np.ceil(np.maximum(t_dist, t_vel) / contracts.DT - 1e-9).astype(np.int64)

    def velocities(self, q_goal: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """(N, 7, 79) float32 per-step mean velocities of the minimum-jerk profiles."""
        k = np.arange(contracts.NUM_STEPS + 1)
        u = np.minimum(k[None, :] / steps[:, None], 1.0)
        q = self.q_home + (q_goal - self.q_home)[:, None, :] * minimum_jerk(u)[:, :, None]
        qdot = np.diff(q, axis=1) / contracts.DT
        return np.ascontiguousarray(qdot.transpose(0, 2, 1)).astype(contracts.TRAJECTORY_DTYPE)

    def plan(self, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Plan and verify demonstrations for (N, 3) goals.

        Returns trajectories (N, 7, 79) float32, active steps (N,) int32 and executed end states
        (N, 6).  Raises RuntimeError if any demonstration misses its acceptance checks.
        """
        cfg = self.config
        goals = reward.check_task_states(goals)
        q_goal = self.solve_goals(goals)
        steps = self.durations(goals, q_goal)
        traj = self.velocities(q_goal, steps)
        if np.any(np.abs(traj) > contracts.JOINT_VELOCITY_LIMIT[None, :, None]):
            raise RuntimeError('a demonstration exceeds the joint velocity limits')
        res = kinematics.execute_kinematic(self.kin, traj, check_table=True)
        e_p, e_yaw = reward.errors(res.end_states, goals)
        failed = ((e_p > cfg.position_tolerance) | (np.abs(e_yaw) > cfg.yaw_tolerance)
                  | (res.item_status != 0))
        if np.any(failed):
            i = int(np.argmax(failed))
            raise RuntimeError(
                f'{int(failed.sum())} demonstrations fail the acceptance checks; first: goal '
                f'{goals[i].tolist()}, position error {e_p[i]:.3g} m, yaw error {e_yaw[i]:.3g} '
                f'rad, item status {int(res.item_status[i])}')
        return traj, steps.astype(np.int32), res.end_states

    def plan_checked(self, goals: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`plan` without raising: (trajectories, steps, end states, ok (N,) bool), ok
        where the IK converged and the demonstration passes every acceptance check of plan()."""
        cfg = self.config
        goals = reward.check_task_states(goals)
        target = reward.grasp_pose(goals)
        q_goal, residual = self.solve_poses(target[:, :3], target[:, 5])
        ok = residual <= 1e-8
        steps = self._raw_steps(goals, q_goal)
        ok &= steps <= contracts.NUM_STEPS
        steps = np.clip(steps, 1, contracts.NUM_STEPS)
        traj = self.velocities(q_goal, steps)
        ok &= np.all(np.abs(traj) <= contracts.JOINT_VELOCITY_LIMIT[None, :, None], axis=(1, 2))
        res = kinematics.execute_kinematic(self.kin, traj, check_table=True)
        e_p, e_yaw = reward.errors(res.end_states, goals)
        ok &= ((e_p <= cfg.position_tolerance) & (np.abs(e_yaw) <= cfg.yaw_tolerance)
               & (res.item_status == 0))
        return traj, steps.astype(np.int32), res.end_states, ok


PLANNERS = ('v1', 'human')
"""Planner names: 'v1' (this module's straight minimum-jerk planner, the study's v1 data, the
default) and 'human' (yumi_sim_bridge.human_planner: human-like variation)."""
DEFAULT_PLANNER = 'v1'


def make_planner(name: str = DEFAULT_PLANNER, config: PlannerConfig | None = None,
                 kin: kinematics.ArmKinematics | None = None) -> DemonstrationPlanner:
    """The planner called ``name`` (PLANNERS), with its default config unless one is given."""
    if name == 'v1':
        return DemonstrationPlanner(kin=kin, config=config)
    if name == 'human':
        # deferred: circular import (human_planner subclasses this module's planner)
        from yumi_sim_bridge.human_planner import HumanDemonstrationPlanner, HumanPlannerConfig
        if config is not None and not isinstance(config, HumanPlannerConfig):
            raise TypeError("planner 'human' takes a HumanPlannerConfig")
        return HumanDemonstrationPlanner(kin=kin, config=config)
    raise ValueError(f'unknown planner {name!r}; expected one of {PLANNERS}')


def build_dataset(size: int = DEFAULT_SIZE, seed: int = 0, config: PlannerConfig | None = None,
                  progress: bool = False, planner: str = DEFAULT_PLANNER) -> Dataset:
    """Plan ``size`` demonstrations for goals drawn with ``seed``; returns the Dataset.

    ``planner`` names the planner (PLANNERS); 'v1' is this module's, bit for bit the data of
    results/study.  The metadata records the planner's name and every setting.
    """
    pl = make_planner(planner, config)
    cfg = pl.config
    goals = sample_goals(size, seed)
    traj = np.empty((size,) + contracts.TRAJECTORY_SHAPE, dtype=contracts.TRAJECTORY_DTYPE)
    steps = np.empty(size, dtype=np.int32)
    ends = np.empty((size, contracts.END_STATE_DIM))
    attempts = np.zeros(size, dtype=np.int64)
    bar = None
    if progress:
        bar = tqdm(total=size, unit='demo', desc='demonstrations')
    start = time.perf_counter()
    for lo in range(0, size, cfg.chunk):
        sl = slice(lo, min(lo + cfg.chunk, size))
        if planner == 'v1':
            traj[sl], steps[sl], ends[sl] = pl.plan(goals[sl])
        else:
            plan, attempts[sl] = pl.plan_seeded(  # type: ignore[attr-defined]
                goals[sl], seed, np.arange(sl.start, sl.stop))
            traj[sl], steps[sl], ends[sl] = plan.trajectories, plan.active_steps, plan.end_states
        if bar is not None:
            bar.update(sl.stop - sl.start)
    if bar is not None:
        bar.close()
    elapsed = time.perf_counter() - start
    e_p, e_yaw = reward.errors(ends, goals)
    LOG.info('planned %d demonstrations (planner %s) in %.1f s (max error %.2g m, %.2g rad)',
             size, planner, elapsed, e_p.max(), np.abs(e_yaw).max())
    metadata = {
        'kind': 'yumi_sim_bridge demonstrations',
        'seed': int(seed),
        'goal_sampling': 'uniform on contracts.TASK_LOW..TASK_HIGH, numpy default_rng(seed)',
        'planner_name': planner,
        'planner': asdict(cfg),
        'home_pose': contracts.HOME_POSE.tolist(),
        'urdf_model': urdf_model.generated_urdf().parent.name,
        'versions': package_versions('numpy', 'pybullet', 'rtb-data', 'torch'),
        'max_position_error_m': float(e_p.max()),
        'max_yaw_error_rad': float(np.abs(e_yaw).max()),
        'active_steps_range': [int(steps.min()), int(steps.max())],
        'build_seconds': round(elapsed, 3),
    }
    if planner != 'v1':
        metadata['median_position_error_m'] = float(np.median(e_p))
        metadata['redraws'] = {'demonstrations_redrawn': int(np.count_nonzero(attempts)),
                               'total_redraws': int(attempts.sum()),
                               'most_draws': int(attempts.max()) + 1}
    return Dataset(trajectories=traj, goals=goals, end_states=ends, active_steps=steps,
                   metadata=metadata)


def main(argv: list[str] | None = None) -> int:
    """Console script ``build_demonstrations``."""
    parser = argparse.ArgumentParser(
        prog='build_demonstrations',
        description='Plan YuMi picking demonstrations (N, 7, 79) and save them as a data set, '
                    "report a data set's structure (--structure), or import recorded ones "
                    'from a ROS 2 bag (--from-bag).')
    parser.add_argument('--output', help='data set folder to write')
    parser.add_argument('--size', type=int, default=DEFAULT_SIZE,
                        help=f'number of demonstrations (default {DEFAULT_SIZE}, the paper)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the goal sampling')
    parser.add_argument('--planner', choices=PLANNERS, default=DEFAULT_PLANNER,
                        help=f'demonstration planner (default {DEFAULT_PLANNER}; human: '
                             'human-like variation, yumi_sim_bridge.human_planner)')
    parser.add_argument('--structure', action='store_true',
                        help='print the structure of the planned data set (3-NN radii, '
                             'principal components, goal reachability: '
                             'yumi_sim_bridge.dataset_structure); --output is then optional')
    parser.add_argument('--from-bag', metavar='BAG',
                        help='import demonstrations from a ROS 2 bag (rosbag2 folder, MCAP or '
                             'sqlite3, or a bare .mcap file): yumi_sim_bridge.bag_import')
    parser.add_argument('--topic', help='with --from-bag: the sensor_msgs/JointState or '
                                        'trajectory_msgs/JointTrajectory topic')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing data set at --output')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format='%(levelname)s %(name)s: %(message)s')
    if args.output and Path(args.output).exists() and not args.overwrite:
        parser.error(f'{args.output} already exists; pass --overwrite to replace it')
    if args.from_bag:
        if not args.topic or not args.output:
            parser.error('--from-bag needs --topic and --output')
        return bag_import.run_import(args.from_bag, args.topic, args.output, args.overwrite)
    if args.size < 1:
        parser.error('--size must be positive')
    if args.seed < 0:
        parser.error('--seed must be non-negative')
    if not args.output and not args.structure:
        parser.error('--output is required (unless --structure or --from-bag)')
    ds = build_dataset(args.size, args.seed, progress=not args.no_progress,
                       planner=args.planner)
    if args.output:
        path = save_dataset(args.output, ds, overwrite=args.overwrite)
        print(f'wrote {len(ds)} demonstrations to {path} (planner {args.planner}, sha256 '
              f'{ds.sha256[:12]}, active steps {ds.metadata["active_steps_range"]}, max error '
              f'{ds.metadata["max_position_error_m"]:.2g} m / '
              f'{ds.metadata["max_yaw_error_rad"]:.2g} rad)')
    if args.structure:
        # deferred: circular import (dataset_structure uses this module's make_planner)
        from yumi_sim_bridge import dataset_structure
        report = dataset_structure.structure(ds, planner=args.planner)
        print(dataset_structure.format_structure(report))
    return 0


if __name__ == '__main__':
    sys.exit(main())
