# The paper's sizes (Section 6): every value is the default of latent_campaign.profiles.Profile,
# whose sections take their defaults from the cores (evaluation: evaluator.settings.
# EvaluationSettings; models: the 'paper' train config of generative_models.grid, 10000 VAE /
# 1000 InfoGAN epochs, all 18 grid models; baseline.kinds [white], faithful_em.configs [paper],
# policies.label_budgets [600, 1200]: v1's runs).  See every resolved value with
#   campaign --profile paper --print-config
name: paper
