# One batch of samples an evaluator used, enough to recompute every measure from a bag
# (evaluator.samples.SampleRecord; kinds and the fields each uses are documented there).
string KIND_INTERVENTION=intervention            # DiP/DiR: latents with dim l fixed to I_d
string KIND_TRAINING_RESAMPLE=training_resample  # DiP/DiR: resampled training end states S_r
string KIND_L3_NEIGHBOURHOOD=l3_neighbourhood    # L3: points in the eps-ball of anchor i
string KIND_PR_GENERATED=pr_generated            # precision/recall: generated trajectories
string KIND_PR_REFERENCE=pr_reference            # precision/recall: training trajectories

std_msgs/Header header
string evaluation_id      # unique per evaluation goal
string model_id
string kind               # KIND_*
int32 latent_index        # intervened latent dim l, or the L3 anchor index (-1 when unused)
int32 intervention_index  # d in 0 .. D-1 (-1 when unused)
float64 intervention_value  # I_d (NaN when unused)
int32 resample_index      # r in 0 .. p-1 (-1 when unused)
int32 batch_index         # batch b of the precision/recall sets (-1 when unused)
Float32Tensor latents     # [n, N_alpha] (empty when unused)
Float32Tensor end_states  # [n, 6] (empty when unused)
Float32Tensor trajectories  # [n, 7, 79] (empty when unused)
int64[] training_indices  # rows of the demonstration set (training_resample, pr_reference)
