# What a trajectory_generator node serves (latched: RELIABLE + TRANSIENT_LOCAL, depth 1).
string FAMILY_VAE=vae
string FAMILY_INFOGAN=infogan
string PRIOR_NORMAL=normal    # N(0, I), beta-VAE
string PRIOR_UNIFORM=uniform  # U(-1, 1), InfoGAN

string model_id      # stable id, e.g. VAE1 .. VAE9, GAN1 .. GAN9
string family        # FAMILY_*
uint32 latent_dim    # N_alpha
string prior         # PRIOR_*
string checkpoint    # folder the weights were loaded from
string spec_json     # the model's full JSON spec (hyperparameters, final losses, data set hash)
