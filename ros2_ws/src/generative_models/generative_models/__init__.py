"""beta-VAE and InfoGAN trajectory models: training, checkpoints, registry; the
trajectory_generator node."""
