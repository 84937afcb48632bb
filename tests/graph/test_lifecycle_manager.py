"""The lifecycle_manager with real node processes: it brings a campaign job's graph up in order
and down in reverse order (the order observed from the nodes' own log lines), a refused
transition stops the start-up naming the node and its reason while the manager keeps serving,
and a managed node killed with SIGKILL is reported on /diagnostics within the heartbeat timeout.
The deploy graph's order: tests/latent_deploy/test_deploy_lifecycle.py."""
from __future__ import annotations

import os
import signal
import time

import pytest

from latent_policy_bringup.graphs import GRAPHS
from latent_policy_lifecycle import lifecycle as lc
from lp_testing import (
    clean_fastdds_shm,
    lifecycle_command,
    lifecycle_manager,
    lifecycle_manager_clients,
    logged_transitions,
    subscribe_diagnostics,
)

NS = '/lm'
OFF = {'autostart': False}
MANAGER_STATUS = f'{NS}/lifecycle_manager: lifecycle manager'


def test_a_campaign_job_graph_comes_up_and_goes_down_through_the_manager(tmp_path):
    from latent_campaign import jobs
    from latent_campaign.profiles import PROFILES
    from latent_policy_commander.commander import EVALUATE
    ctx = jobs.JobContext(folder=str(tmp_path), profile=PROFILES['tiny'], device='cpu',
                          name='lmcampaign', domain_base=1 + (os.getpid() * 7 + 50) % 100,
                          run_token='lifecycle')
    nodes = GRAPHS['evaluation'].managed  # the graph's manager's node_names
    assert nodes == ('yumi_sim', 'trajectory_generator', 'evaluator')
    job = 'evaluation_M'
    with jobs.job_graph(ctx, job, jobs.JobStop(ctx), 'evaluation') as tasks:
        tasks.wait_until_ready(EVALUATE, 120.0)
        assert tasks.graph.procs[lc.MANAGER].alive()
        up = logged_transitions({n: tmp_path / 'logs' / job / f'{n}.log' for n in nodes})
    assert up == [(n, 'configure') for n in nodes] + [(n, 'activate') for n in nodes]
    back = nodes[::-1]
    assert logged_transitions({n: tmp_path / 'logs' / job / f'{n}.log' for n in nodes}) == up + [
        (n, t) for t in ('deactivate', 'cleanup', 'shutdown') for n in back]
    manager_log = (tmp_path / 'logs' / job / f'{lc.MANAGER}.log').read_text()
    assert 'startup: 6 transitions' in manager_log and 'shutdown: 9 transitions' in manager_log


def test_a_refused_configure_stops_the_startup_naming_the_node(launch, ros_client):
    from std_srvs.srv import Trigger
    launch('yumi_sim_bridge', 'yumi_sim', params=OFF, namespace=NS)
    # A bad parameter: a results folder in which no file can be created fails configure.
    evaluator = launch('evaluator', 'evaluator', namespace=NS,
                       params={**OFF, 'results_root': '/proc/lp_not_writable'})
    manager = lifecycle_manager(launch, NS, ('yumi_sim', 'evaluator'), autostart=True)
    diags: list = []
    subscribe_diagnostics(ros_client, diags)
    manage, active = lifecycle_manager_clients(ros_client, NS)
    ros_client.wait_for_service(active, 180.0, proc=manager)
    answer = [None]

    def refused():
        answer[0] = ros_client.call(active, Trigger.Request())
        return 'refused' in answer[0].message
    assert ros_client.spin_until(refused, 240.0), answer[0].message  # autostart's STARTUP
    msg = answer[0].message
    assert answer[0].success is False
    assert 'evaluator refused configure (in state unconfigured, now unconfigured)' in msg, msg
    assert 'results_root /proc/lp_not_writable cannot be written' in msg, msg  # its reason
    assert ros_client.spin_until(lambda: any(
        s.name == MANAGER_STATUS and s.level == b'\x02' and 'evaluator refused' in s.message
        for s in diags), 10.0)
    assert any(s.name == f'{NS}/lifecycle_manager: evaluator' and s.level == b'\x02'
               for s in diags)
    # The sequence stopped there: yumi_sim was configured, nobody was activated; the manager
    # and the refusing node keep running and a later command is served.
    again = lifecycle_command(ros_client, manage, lc.STARTUP)
    assert not again.success and again.failed_node == 'evaluator'
    assert dict(zip(again.node_names, again.node_states)) == {'yumi_sim': 'inactive',
                                                              'evaluator': 'unconfigured'}
    reset = lifecycle_command(ros_client, manage, lc.RESET)
    assert reset.success and list(reset.transitions) == [
        'yumi_sim: inactive --cleanup--> unconfigured']
    assert manager.alive() and evaluator.alive()


@pytest.mark.parametrize('timeout', [2.0])
def test_a_killed_managed_node_is_reported_within_the_heartbeat_timeout(
        launch, ros_client, timeout):
    from std_srvs.srv import Trigger

    sim = launch('yumi_sim_bridge', 'yumi_sim', params=OFF, namespace=NS)
    manager = lifecycle_manager(launch, NS, ('yumi_sim',), autostart=True,
                                heartbeat_timeout=timeout)
    diags: list = []
    subscribe_diagnostics(ros_client, diags)
    _, active = lifecycle_manager_clients(ros_client, NS)
    ros_client.wait_for_service(active, 180.0, proc=manager)
    assert ros_client.spin_until(
        lambda: ros_client.call(active, Trigger.Request()).success, 240.0)
    assert ros_client.spin_until(lambda: any(s.name == MANAGER_STATUS and s.level == b'\x00'
                                             for s in diags), 10.0)
    try:
        os.kill(sim.pid, signal.SIGKILL)
        killed = time.monotonic()
        mark = len(diags)

        def reported():
            return any(s.name == MANAGER_STATUS and s.level == b'\x02'
                       and 'no heartbeat from yumi_sim' in s.message for s in diags[mark:])
        assert ros_client.spin_until(reported, timeout + 10.0)
        seen = time.monotonic() - killed
        # The node's last status came up to 1 s (its diagnostics period) before the kill; the
        # manager looks once a second: timeout + 1 s, plus 1 s for a loaded machine.
        assert seen <= timeout + 2.0, seen
        node = [s for s in diags[mark:] if s.name == f'{NS}/lifecycle_manager: yumi_sim'][-1]
        assert node.level == b'\x02' and 'dead or unresponsive' in node.message
        res = ros_client.call(active, Trigger.Request())
        assert not res.success and 'yumi_sim' in res.message
        assert manager.alive()
    finally:
        clean_fastdds_shm()
