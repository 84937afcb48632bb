# A campaign for 2 CPU cores: 2000 demonstrations, the 6 models of the grid's diagonal
# (generative_models.grid.QUICK_IDS, the 'quick' train config: 150 VAE / 200 InfoGAN epochs),
# smaller evaluation sets, one policy seed of 25 EM iterations of 48 episodes.
base: paper
name: quick
dataset:
  size: 2000
models:
  train_config: quick
evaluation:
  samples_per_intervention: 100
  resamples: 2
  l3_anchors: 20
  l3_points: 200
  l3_train: 140
  pr_samples: 2000
policies:
  seeds: [0]
em:
  iterations: 25
  batch_size: 48
