# One batch of samples an evaluator used, enough to recompute every measure from a bag.
string KIND_TRAINING_END_STATES=training_end_states  # resampled end states of the data set
string KIND_INTERVENTION=intervention                # DiP/DiR: latents with one dim fixed
string KIND_L3_NEIGHBOURHOOD=l3_neighbourhood        # L3: points in an eps-ball around an anchor
string KIND_PR_GENERATED=pr_generated                # precision/recall: generated trajectories
string KIND_PR_REAL=pr_real                          # precision/recall: training trajectories

std_msgs/Header header
string evaluation_id      # unique per evaluation goal
string model_id
string kind               # KIND_*
int32 latent_index        # intervened latent dim (-1 when not an intervention)
int32 intervention_index  # 0 .. D-1 (-1 when not an intervention)
float64 intervention_value
int32 resample_index      # DiP/DiR training resample 0 .. p-1, L3 anchor index (-1 otherwise)
int32 sequence            # batch number within (kind, indices) when a batch is split
Float32Tensor latents     # [n, N_alpha] (empty for data-set samples)
Float32Tensor end_states  # [n, 6]
Float32Tensor trajectories  # [n, 7, 79] for precision/recall, else empty
