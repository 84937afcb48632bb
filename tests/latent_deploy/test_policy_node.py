"""The managed visuomotor_policy graph (yumi_sim, trajectory_generator, visuomotor_policy as
separate processes, autostart off): lifecycle transitions through ~/change_state, picks refused
with a reason while not active, diagnostics on /diagnostics with levels, bad images / goals /
controller trajectories refused while every node keeps serving."""
from __future__ import annotations

import numpy as np

NS = '/d'


def _lifecycle(ros_client, node):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    change = ros_client.node.create_client(ChangeState, f'{NS}/{node}/change_state')
    get = ros_client.node.create_client(GetState, f'{NS}/{node}/get_state')
    ros_client.wait_for_service(change, 180.0)

    def transition(label):
        ok = ros_client.call(change, ChangeState.Request(transition=Transition(label=label)))
        return ok.success, ros_client.call(get, GetState.Request()).current_state.label
    return transition


def test_lifecycle_diagnostics_and_bad_inputs(launch, ros_client, tiny_policy, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.action import ActionClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from trajectory_msgs.msg import JointTrajectory

    from latent_deploy.bundle import export_bundle
    from latent_policy_common import conversions as cv
    from latent_policy_msgs.action import PickObject
    from latent_policy_msgs.msg import SceneOutcome
    run, models = tiny_policy
    bundle = export_bundle(run, tmp_path / 'bundle', models, 'VAE1')
    off = {'autostart': False}
    procs = [launch('yumi_sim_bridge', 'yumi_sim', params=off, namespace=NS),
             launch('generative_models', 'trajectory_generator', namespace=NS, params={
                 **off, 'models_dir': str(bundle / 'models'), 'model': 'VAE1'}),
             launch('latent_deploy', 'visuomotor_policy', namespace=NS, params={
                 **off, 'bundle': str(bundle), 'pick_timeout': 20.0})]
    diags, outcomes = [], []
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    ros_client.node.create_subscription(DiagnosticArray, '/diagnostics',
                                        lambda m: diags.extend(m.status), reliable)
    ros_client.node.create_subscription(SceneOutcome, f'{NS}/scene_outcome', outcomes.append,
                                        reliable)
    images = ros_client.node.create_publisher(Image, f'{NS}/camera/image_raw', reliable)
    controller = ros_client.node.create_publisher(
        JointTrajectory, f'{NS}/right_arm_controller/joint_trajectory', reliable)
    pick = ActionClient(ros_client.node, PickObject, f'{NS}/pick')
    assert pick.wait_for_server(timeout_sec=180.0), procs[2].output()  # slow start under load
    nodes = ('yumi_sim', 'trajectory_generator', 'visuomotor_policy')
    lc = {n: _lifecycle(ros_client, n) for n in nodes}

    def run_pick(**kw):
        goal = PickObject.Goal(**kw)
        handle = ros_client.wait_future(pick.send_goal_async(goal), 30.0)
        assert handle.accepted
        return ros_client.wait_future(handle.get_result_async(), 40.0).result

    def latest_status(node, after):
        ros_client.spin_until(lambda: any(s.name == f'{NS}/{node}: ' + s.name.split(': ')[1]
                                          and i >= after for i, s in enumerate(diags)), 5.0)
        return [s for s in diags[after:] if s.name.startswith(f'{NS}/{node}:')][-1]

    # Unconfigured: a goal is refused with the reason; diagnostics say WARN, with the state.
    r = run_pick(source=PickObject.Goal.SOURCE_RESET_SCENE, seed=5)
    assert r.status == PickObject.Result.STATUS_NOT_ACTIVE and 'unconfigured' in r.message
    assert 'change_state' in r.message
    ros_client.spin_until(lambda: {s.name.split(':')[0] for s in diags} >= {
        f'{NS}/{n}' for n in nodes}, 5.0)
    for n in nodes:
        st = latest_status(n, 0)
        assert st.level == b'\x01' and st.hardware_id == n, st
        assert {kv.key: kv.value for kv in st.values}['lifecycle_state'] == 'unconfigured'
    for n in nodes:
        assert lc[n]('configure') == (True, 'inactive')
    r = run_pick(source=PickObject.Goal.SOURCE_RESET_SCENE, seed=5)
    assert r.status == PickObject.Result.STATUS_NOT_ACTIVE and 'inactive' in r.message
    for n in nodes:
        assert lc[n]('activate') == (True, 'active')

    # Active: a pick from a reset scene goes through the whole graph.
    r = run_pick(source=PickObject.Goal.SOURCE_RESET_SCENE, seed=5)
    assert r.status == 0, r.message
    assert 0.0 < r.reward <= 1.0 and len(r.alpha) == 2 and len(r.trajectory.points) == 79
    assert r.latency_sent > 0 and r.latency_execute > 0
    assert ros_client.spin_until(lambda: len(outcomes) >= 1, 5.0)
    assert outcomes[-1].reward == r.reward
    mark = len(diags)
    st = latest_status('visuomotor_policy', mark)
    values = {kv.key: kv.value for kv in st.values}
    assert st.level == b'\x00' and values['model_id'] == 'VAE1', st
    assert float(values['latency_sent_s']) > 0 and values['requests_served'] == '1'

    # Bad images: refused (diagnostics WARN with the reason), the next pick says why.
    good = cv.image_to_msg(np.zeros((128, 128, 3), np.uint8))
    bad = [cv.image_to_msg(np.zeros((100, 200, 3), np.uint8)), Image(encoding='rgb8')]
    mono = Image(height=128, width=128, step=128, encoding='mono8', data=bytes(128 * 128))
    for msg, why in ((mono, 'encoding'), (bad[0], 'aspect'), (bad[1], 'empty')):
        images.publish(msg)
        mark = len(diags)
        r = None
        for _ in range(20):  # until the image has arrived
            r = run_pick(source=PickObject.Goal.SOURCE_LATEST_IMAGE)
            if why in r.message:
                break
        assert r.status == PickObject.Result.STATUS_BAD_IMAGE and why in r.message, r.message
        st = latest_status('visuomotor_policy', mark)
        assert st.level == b'\x01' and why in st.message, st
    images.publish(good)
    ros_client.spin_until(lambda: False, 0.5)
    # Bad goals.
    r = run_pick(source=7)
    assert r.status == PickObject.Result.STATUS_INVALID_GOAL and 'source' in r.message
    r = run_pick(source=0, timeout=-1.0)
    assert r.status == PickObject.Result.STATUS_INVALID_GOAL and 'timeout' in r.message
    # A malformed controller trajectory: the simulator says why, nothing moves.
    n_out = len(outcomes)
    controller.publish(JointTrajectory(joint_names=['a', 'b']))
    assert ros_client.spin_until(lambda: len(outcomes) > n_out, 10.0)
    assert outcomes[-1].status == SceneOutcome.STATUS_REJECTED and 'joint names' in \
        outcomes[-1].message
    # Deactivate keeps the bundle loaded and refuses; activate serves again.
    assert lc['visuomotor_policy']('deactivate') == (True, 'inactive')
    r = run_pick(source=PickObject.Goal.SOURCE_RESET_SCENE, seed=5)
    assert r.status == PickObject.Result.STATUS_NOT_ACTIVE
    assert lc['visuomotor_policy']('activate') == (True, 'active')
    r2 = run_pick(source=PickObject.Goal.SOURCE_RESET_SCENE, seed=5)
    assert r2.status == 0 and r2.reward == outcomes[n_out - 1].reward
    for n in nodes:
        assert lc[n]('deactivate') == (True, 'inactive')
        assert lc[n]('cleanup') == (True, 'unconfigured')
    assert all(p.alive() for p in procs)
