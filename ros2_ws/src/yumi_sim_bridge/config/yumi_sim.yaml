# Parameters of the yumi_sim node (yumi_sim_bridge.sim_node); load with
#   --ros-args --params-file <install>/share/yumi_sim_bridge/config/yumi_sim.yaml
/**:
  ros__parameters:
    seed: 0                    # scene drawn at start-up (reset_scene sets others)
    execution_mode: kinematic  # default for execute_trajectories: kinematic | physics
    image_width: 128           # observation image (policy input)
    image_height: 128
    gravity: false             # physics mode under gravity
    joint_state_rate: 2.0      # Hz, the arm's current configuration on joint_states
    motion_realtime: true      # as_motion executions publish one joint state per 0.1 s
    check_table: true          # compute the below-table item flag (kinematic mode)
    publish_on_reset: true     # camera/image_raw + camera_info on every reset_scene
    camera_eye: [1.0, -0.15, 0.62]   # m, world frame; sees the whole patch past the arm
    camera_target: [0.31, -0.15, 0.0]
