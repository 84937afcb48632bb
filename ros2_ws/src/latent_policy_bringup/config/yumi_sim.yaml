# Parameters of the yumi_sim node (yumi_sim_bridge.sim_node): every parameter it declares, with
# its default.  Loaded by the graphs of latent_policy_bringup.graphs (campaign jobs, deploy,
# launch files, docker/compose.yaml); by hand:
#   ros2 run yumi_sim_bridge yumi_sim --ros-args --params-file \
#     <install>/share/latent_policy_bringup/config/yumi_sim.yaml
# The key /**/yumi_sim matches the node in any namespace (a plain "yumi_sim:" would match
# /yumi_sim only).  ro: read-only (fixed at start-up); live: applied at run time.
/**/yumi_sim:
  ros__parameters:
    # managed node (latent_policy_common.managed)
    autostart: true              # ro: configure and activate at start-up (false: wait for ~/change_state)
    hardware_id: yumi_sim        # ro: hardware_id of its diagnostic status (default: the node name)
    diagnostics_rate: 1.0        # ro: Hz of /diagnostics (0: none)
    # scene
    seed: 0                      # ro: seed of the scene drawn at start-up (reset_scene draws others)
    execution_mode: kinematic    # ro: default of execute_trajectories: kinematic | physics
    image_width: 128             # ro: observation image width (px, the policy input)
    image_height: 128            # ro: observation image height (px)
    gravity: false               # ro: physics mode under gravity
    joint_state_rate: 2.0        # live: Hz of joint_states (the arm's configuration), 0 = off
    motion_realtime: true        # live: as_motion executions publish one joint state per 0.1 s
    check_table: true            # live: compute the below-table item flag (kinematic mode)
    publish_on_reset: true       # live: camera/image_raw + camera_info on every reset_scene
    camera_eye: [1.0, -0.15, 0.62]    # ro: camera position, world frame [x, y, z] (m)
    camera_target: [0.31, -0.15, 0.0]  # ro: point the camera looks at [x, y, z] (m)
    publish_camera_on_motion: true     # live: camera image before and after a controller trajectory
    # limits of one request (docs/nodes.md "Limits")
    max_trajectories: 16384      # ro: most trajectories per kinematic execute request
    max_physics_trajectories: 16  # ro: most trajectories per physics-mode execute request
    max_image_pixels: 1048576    # ro: most pixels (width x height) of one image
    max_batch_pixels: 4194304    # ro: most pixels over all images of one reset_scenes
    max_scenes: 4096             # ro: most seeds per reset_scenes
