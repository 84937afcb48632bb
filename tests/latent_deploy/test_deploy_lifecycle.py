"""The lifecycle_manager brings the deploy graph (yumi_sim, trajectory_generator,
visuomotor_policy as separate processes, autostart off) up in order and down in reverse order,
as the nodes themselves report it: each node's transition events (rclpy's ~/transition_event)
and, for the order across processes, the time stamps of their own log lines."""
from __future__ import annotations

from latent_policy_lifecycle import lifecycle as lc
from lp_testing import (
    lifecycle_command,
    lifecycle_manager,
    lifecycle_manager_clients,
    logged_transitions,
    subscribe_diagnostics,
)

NS = '/lm'
DEPLOY_NODES = ('yumi_sim', 'trajectory_generator', 'visuomotor_policy')
OFF = {'autostart': False}


def test_manager_brings_the_deploy_graph_up_in_order_and_down_in_reverse(
        launch, ros_client, tiny_policy, tmp_path):
    from lifecycle_msgs.msg import TransitionEvent
    from std_srvs.srv import Trigger

    from latent_deploy.bundle import export_bundle
    run, models = tiny_policy
    bundle = export_bundle(run, tmp_path / 'bundle', models, 'VAE1')
    procs = [launch('yumi_sim_bridge', 'yumi_sim', params=OFF, namespace=NS),
             launch('generative_models', 'trajectory_generator', namespace=NS, params={
                 **OFF, 'models_dir': str(bundle / 'models'), 'model': 'VAE1'}),
             launch('latent_deploy', 'visuomotor_policy', namespace=NS,
                    params={**OFF, 'bundle': str(bundle)})]
    logs = {n: p.log_path for n, p in zip(DEPLOY_NODES, procs)}
    manager = lifecycle_manager(launch, NS, DEPLOY_NODES)
    # What the nodes themselves publish on each transition (rclpy's ~/transition_event).
    observed: list[tuple[str, str]] = []
    for n in DEPLOY_NODES:
        ros_client.node.create_subscription(
            TransitionEvent, f'{NS}/{n}/transition_event',
            lambda m, n=n: observed.append((n, m.goal_state.label))
            if m.goal_state.label in lc.PRIMARY_STATES else None, 100)
    diags: list = []
    subscribe_diagnostics(ros_client, diags)
    manage, active = lifecycle_manager_clients(ros_client, NS)
    ros_client.wait_for_service(manage, 180.0, proc=manager)
    ros_client.wait_for_service(active, 30.0, proc=manager)
    assert ros_client.call(active, Trigger.Request()).success is False  # nothing started yet
    # Every node's transition_event publisher discovered first (the events are not latched: one
    # published before the subscription matched would be lost; seen under load).
    assert ros_client.spin_until(lambda: all(
        ros_client.node.count_publishers(f'{NS}/{n}/transition_event') for n in DEPLOY_NODES),
        60.0), 'a transition_event publisher was not discovered'

    up = lifecycle_command(ros_client, manage, lc.STARTUP)
    assert up.success, up.message
    want_up = [(n, 'inactive') for n in DEPLOY_NODES] + [(n, 'active') for n in DEPLOY_NODES]
    assert [(t.split(': ')[0], t.rsplit(' ', 1)[1]) for t in up.transitions] == want_up
    assert up.transitions[0] == 'yumi_sim: unconfigured --configure--> inactive'
    assert list(up.node_states) == ['active'] * 3 and list(up.node_names) == list(DEPLOY_NODES)
    assert ros_client.spin_until(lambda: len(observed) >= 6, 10.0), observed
    assert sorted(observed) == sorted(want_up)  # events of several publishers: any order
    assert logged_transitions(logs) == [(n, 'configure') for n in DEPLOY_NODES] + [
        (n, 'activate') for n in DEPLOY_NODES]
    assert ros_client.call(active, Trigger.Request()).success
    assert ros_client.spin_until(lambda: any(
        s.name == f'{NS}/lifecycle_manager: lifecycle manager' and s.level == b'\x00'
        for s in diags), 10.0)

    again = lifecycle_command(ros_client, manage, lc.STARTUP)  # done transitions are skipped
    assert again.success and list(again.transitions) == []

    observed.clear()
    down = lifecycle_command(ros_client, manage, lc.SHUTDOWN)
    assert down.success, down.message
    back = DEPLOY_NODES[::-1]
    want_down = ([(n, 'inactive') for n in back] + [(n, 'unconfigured') for n in back]
                 + [(n, 'finalized') for n in back])
    assert ros_client.spin_until(lambda: len(observed) >= 9, 10.0), observed
    assert sorted(observed) == sorted(want_down)
    assert logged_transitions(logs)[6:] == [(n, t) for t in ('deactivate', 'cleanup', 'shutdown')
                                            for n in back]
    assert [t.split(': ')[0] for t in down.transitions] == [n for n, _ in want_down]
    assert list(down.node_states) == ['finalized'] * 3
