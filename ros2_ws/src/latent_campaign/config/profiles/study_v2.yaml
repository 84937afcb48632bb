# Study v2 (issue 23): the study's sizes on demonstrations a person could have given, with the
# InfoGAN samples smoothed as the authors' evaluation smoothed theirs, a longer EM budget, a
# stronger direct-search baseline and the faithful-EM comparison split in two.  v1 stays
# reproducible under --profile study (results/study).
#   dataset.planner human: yumi_sim_bridge/human_planner.py (named sources of variation with
#     their magnitudes and citations; 3-NN radius median 0.65 against v1's 0.118)
#   models.train_config study_v2: the 'study' training; InfoGAN samples averaged over 21 steps
#     after generation (generative_models.grid TrainConfig.sample_smoothing,
#     docs/infogan_diagnosis.md)
#   em.iterations 50 (2400 episodes): v1's curves still rose at 1200; labels also at 600 / 1200
#   baseline.kinds white and rbf8 (smooth correlated noise in trajectory space), 12000
#     episodes each (5x the EM budget), 2 seeds
#   faithful_em.configs paper and paper_same_m_updates: eqs. (5)/(6) with the paper's 12 M-step
#     updates and with the tuned 96, so the pair separates the update count from the equations
base: study
name: study_v2
dataset:
  planner: human
models:
  train_config: study_v2
em:
  iterations: 50
policies:
  label_budgets: [600, 1200, 2400]
baseline:
  kinds: [white, rbf8]
faithful_em:
  configs: [paper, paper_same_m_updates]
