# The scene's outcome of one trajectory received on right_arm_controller/joint_trajectory.
uint8 STATUS_OK=0
uint8 STATUS_REJECTED=1        # the trajectory was malformed (see message); nothing moved
uint8 ITEM_CLIPPED=1           # item_status bit: a joint was clipped at its position limit
uint8 ITEM_BELOW_TABLE=2       # item_status bit: the TCP went below the table top

std_msgs/Header header
builtin_interfaces/Time trajectory_stamp   # header.stamp of the JointTrajectory executed
uint8 status
string message
string mode                    # kinematic | physics
float64[] end_state            # [6] x, y, z, roll, pitch, yaw of the right TCP
float64 reward                 # terminal reward in [0, 1]
bool success
uint8 item_status              # ITEM_* bits
geometry_msgs/Pose2D task_state  # the object's x, y, yaw during the execution
