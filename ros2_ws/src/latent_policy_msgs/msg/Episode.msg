# One EM episode (Algorithm 1): state, latent action, trajectory, outcome.
# Published reliably by em_trainer so that a bag of a run holds the whole learning curve.
std_msgs/Header header
string run_id                          # model id / seed / method of the training run
string model_id                        # generative model used ('' for the trajectory-space baseline)
uint32 seed                            # training-run seed
uint32 iteration                       # EM iteration (0-based)
uint32 index                           # episode index within the iteration
uint64 episodes_so_far                 # cumulative episodes including this one
uint64 scene_seed                      # seed that reproduces the scene and its observation image
sensor_msgs/Image observation          # s_i, the RGB image the policy saw (may be empty when not kept)
geometry_msgs/Pose2D task_state        # z_i: object x, y (m), yaw (rad)
float32[] latent_action                # alpha_i, sampled from pi_theta(alpha | s_i)
Float32Tensor trajectory               # tau_i = g(alpha_i), shape [7, 79], rad/s
float64[6] end_state                   # x, y, z (m), roll, pitch, yaw (rad) of the right TCP
float64 reward                         # terminal reward r_i in [0, 1]
bool success                           # task success predicate
