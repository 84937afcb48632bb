# The tests' campaign (tests/latent_campaign/test_campaign.py): the quick profile's models and
# stages at sizes that run in minutes.
base: quick
name: tiny
dataset:
  size: 400
models:
  vae_epochs: 10
  gan_epochs: 5
evaluation:
  samples_per_intervention: 30
  resamples: 1
  permutations: 50
  l3_anchors: 5
  l3_points: 60
  l3_train: 40
  pr_samples: 300
em:
  iterations: 3
  batch_size: 16
faithful_em:
  seeds: [0]
