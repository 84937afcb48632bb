# The scene's outcome of one trajectory received on right_arm_controller/joint_trajectory.
uint8 STATUS_OK=0
uint8 STATUS_REJECTED=1        # the trajectory was malformed (see message); nothing moved
uint8 STATUS_STOPPED=2         # stopped before its end (an empty trajectory, a reset): the
                               # outcome of the motion as far as it ran (steps_executed)
uint8 STATUS_PREEMPTED=3       # replaced by a newer trajectory: as STATUS_STOPPED

std_msgs/Header header
builtin_interfaces/Time trajectory_stamp   # header.stamp of the JointTrajectory executed
uint8 status
string message
string mode                    # kinematic | physics
float64[] end_state            # [6] x, y, z, roll, pitch, yaw of the right TCP where the
                               # motion ended ([] when it never started)
float64 reward                 # terminal reward in [0, 1] of that end state
bool success
uint8 item_status              # ItemStatus bits (msg/ItemStatus.msg)
geometry_msgs/Pose2D task_state  # the object's x, y, yaw during the execution
uint8 steps_executed           # velocity steps the arm executed (79: the whole trajectory)
