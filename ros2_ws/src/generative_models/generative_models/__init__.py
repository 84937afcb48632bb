"""beta-VAE and InfoGAN trajectory models: training, checkpoints, registry, generator node.

ROS-free core (paper Section 5.1, Appendix C):

- ``grid``: ModelSpec, TrainConfig, PAPER_GRID (VAE1..VAE9, GAN1..GAN9), QUICK_IDS, profiles.
- ``training``: train(spec, dataset, out_dir, ...) and the train_generative_model CLI (main).
- ``registry``: list_models(models_dir), load_model(path_or_id, models_dir, device).
- ``model``: TrajectoryModel.generate(latents) -> (N, 7, 79), .sample_prior(n, seed).
- ``architectures``, ``vae``, ``infogan``: the networks, losses, beta schedule and scaler.
- ``synthetic``: a synthetic demonstration set of the right shape for development.
"""
