# Parameters of the trajectory_generator node (generative_models.generator_node): every
# parameter it declares, with its default (key /**/trajectory_generator: any namespace).
# ro: read-only (fixed at start-up).
/**/trajectory_generator:
  ros__parameters:
    # managed node (latent_policy_common.managed)
    autostart: true              # ro: configure and activate at start-up (false: wait for ~/change_state)
    hardware_id: trajectory_generator  # ro: hardware_id of its diagnostic status (the node name)
    diagnostics_rate: 1.0        # ro: Hz of /diagnostics (0: none)
    # models
    models_dir: runs/quick/models  # ro: registry folder: models/<id>/{weights.pt,spec.json}
    model: ''                    # ro: model served at start-up (id in models_dir, or a folder)
    device: cpu                  # ro: torch device: cpu | cuda | auto
    threads: 1                   # ro: torch CPU threads (1 is fastest on a shared 2-core machine)
    model_cache_size: 4          # ro: loaded models kept (least recently used dropped first)
    max_latents: 16384           # ro: most latents in one generate_trajectories request
