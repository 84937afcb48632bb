"""YuMi pick scene in pybullet: batched kinematics, camera, task sampling and reward,
demonstration planner; the yumi_sim node."""
