# Parameters of the em_trainer node (em_trainer.trainer_node): every parameter it declares, with
# its default (key /**/em_trainer: any namespace).  ro: read-only; live: applied at run time.
# EM trains on the CPU (small networks, each iteration waits on the simulator): no device.
/**/em_trainer:
  ros__parameters:
    # managed node (latent_policy_common.managed)
    autostart: true              # ro: configure and activate at start-up (false: wait for ~/change_state)
    hardware_id: em_trainer      # ro: hardware_id of its diagnostic status (default: the node name)
    diagnostics_rate: 1.0        # ro: Hz of /diagnostics (0: none)
    peer_timeout: 60.0           # live: seconds to wait for the simulator or generator
    publish_images: true         # live: put each observation image into its Episode
    results_root: ''             # ro: folder every output_dir must lie in ("" = not confined)
    max_iterations: 10000        # ro: most EM iterations per goal
    max_batch_size: 1024         # ro: most episodes per iteration
    threads: 1                   # ro: torch CPU threads
