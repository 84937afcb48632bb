# All measures of one generative model (paper Section 5.2, Appendix B, Tables 3-6).
std_msgs/Header header
string model_id
string family
uint32 latent_dim
float64 dip                  # disentangling precision: sum of the three largest d_g
float64 dir                  # disentangling recall: distinct components among them / N_s
float64 l3_mse               # latent local linearity, test MSE of the affine fits (m^2, rad^2)
float64 l3_rmse_x1000        # the authors' convention: sqrt(MSE) x 1000
float64 precision            # Kynkaanniemi et al. 2019, k-NN manifold, trajectory space
float64 recall
string result_json           # the full typed record (settings, seeds, per-latent scores, versions)
