# Parameters of the visuomotor_policy node (latent_deploy.policy_node): every parameter it
# declares, with its default (key /**/visuomotor_policy: any namespace).  Set bundle (or
# policy_run): with neither it cannot configure.  ro: read-only; live: applied at run time.
/**/visuomotor_policy:
  ros__parameters:
    # managed node (latent_policy_common.managed)
    autostart: true              # ro: configure and activate at start-up (false: wait for ~/change_state)
    hardware_id: visuomotor_policy  # ro: hardware_id of its diagnostic status (the node name)
    diagnostics_rate: 1.0        # ro: Hz of /diagnostics (0: none)
    # policy
    bundle: ''                   # ro: policy bundle folder (export_policy)
    policy_run: ''               # ro: EM run folder (used when bundle is empty)
    iteration: -1                # ro: checkpoint of policy_run (-1: latest)
    model: ''                    # ro: model id/folder of policy_run (default: the run folder's parent name)
    models_dir: ''               # ro: registry of policy_run's model
    generator: service           # ro: service: trajectory_generator; bundle: in this process
    pick_timeout: 30.0           # live: time limit (s) of a pick whose goal timeout is 0
    peer_timeout: 10.0           # live: most seconds one reset_scene / generate_trajectories call waits
    threads: 1                   # ro: torch CPU threads
