# Parameters of the trajectory_generator node (generative_models.generator_node).
/**:
  ros__parameters:
    models_dir: runs/quick/models  # registry folder: models/<id>/{weights.pt,spec.json}
    model: ''                      # model served at start-up (id in models_dir, or a folder)
    device: cpu                    # cpu | cuda | auto
    threads: 1                     # torch CPU threads (1 is fastest on a shared 2-core machine)
