# The study: every size the paper's findings need (18 models, 15750 demonstrations, the paper's
# evaluation settings, 3 policy seeds) within 3 hours on 2 CPU cores.  Deviations from the paper,
# stated in the report: epochs and learning rates (generative_models.grid 'study': 140 VAE / 150
# InfoGAN epochs) instead of 10000 / 1000 epochs; 25 EM iterations of 48 episodes per run (the
# budget the EM defaults were tuned at); the baseline runs 10x that budget on 2 seeds; the
# faithful-EM comparison on seed 0.
base: paper
name: study
models:
  train_config: study
em:
  iterations: 25
  batch_size: 48
baseline:
  iterations: 250
  seeds: [0, 1]
faithful_em:
  seeds: [0]
