# The status bits of one executed item: the one home of the item_status values of
# ExecuteTrajectories (uint8[] item_status) and SceneOutcome (uint8 item_status), the simulator
# core's yumi_sim_bridge.kinematics.STATUS_* (tests/graph/test_interfaces.py pins them).
uint8 OK=0
uint8 CLIPPED=1        # a joint reached its position limit and was clipped
uint8 BELOW_TABLE=2    # the TCP went below the table top on the way

uint8 bits             # OK, or CLIPPED | BELOW_TABLE
