"""The lifecycle manager's core (ROS-free): the order of every command's transitions, skipped
transitions, a refusal that stops the sequence naming the node, and the heartbeat."""
from __future__ import annotations

import pytest

from latent_policy_lifecycle import lifecycle as lc

NODES = ('yumi_sim', 'trajectory_generator', 'visuomotor_policy')


class StateMachines:
    """The lifecycle state machine of each node (rclpy's primary states and transitions), with
    a node that refuses a chosen transition the way ManagedNode does (it stays where it was)."""

    def __init__(self, names, refuse: tuple[str, str] | None = None, start=lc.UNCONFIGURED):
        self.states = {n: start for n in names}
        self.refuse, self.calls = refuse, []

    def get_state(self, node):
        return self.states[node]

    def change(self, node, label):
        self.calls.append((node, label))
        assert self.states[node] in lc.DO_FROM[label], (node, label, self.states[node])
        if (node, label) == self.refuse:
            return False
        self.states[node] = lc.TARGET[label]
        return True


def test_startup_configures_all_then_activates_all_in_order_and_shutdown_reverses():
    sm = StateMachines(NODES)
    seq = lc.Sequencer(NODES, sm.get_state, sm.change)
    out = seq.run(lc.STARTUP)
    assert out.success and out.failed_node == ''
    assert sm.calls == [(n, 'configure') for n in NODES] + [(n, 'activate') for n in NODES]
    assert out.transitions[0] == 'yumi_sim: unconfigured --configure--> inactive'
    assert out.transitions[-1] == 'visuomotor_policy: inactive --activate--> active'
    assert out.states == {n: lc.ACTIVE for n in NODES} and seq.all_active()
    sm.calls.clear()
    out = seq.run(lc.SHUTDOWN)
    back = NODES[::-1]
    assert sm.calls == ([(n, 'deactivate') for n in back] + [(n, 'cleanup') for n in back]
                        + [(n, 'shutdown') for n in back])
    assert out.success and set(out.states.values()) == {lc.FINALIZED}


@pytest.mark.parametrize('command,start,calls,end', [
    (lc.PAUSE, lc.ACTIVE, ['deactivate'], lc.INACTIVE),
    (lc.RESUME, lc.INACTIVE, ['activate'], lc.ACTIVE),
    (lc.RESET, lc.ACTIVE, ['deactivate', 'cleanup'], lc.UNCONFIGURED),
    (lc.SHUTDOWN, lc.UNCONFIGURED, ['shutdown'], lc.FINALIZED),
])
def test_each_command_in_its_order(command, start, calls, end):
    sm = StateMachines(NODES, start=start)
    out = lc.Sequencer(NODES, sm.get_state, sm.change).run(command)
    order = NODES if command == lc.RESUME else NODES[::-1]
    assert sm.calls == [(n, label) for label in calls for n in order]
    assert out.success and set(out.states.values()) == {end}


def test_done_transitions_are_skipped_so_a_command_can_be_sent_again():
    sm = StateMachines(NODES)
    sm.states['yumi_sim'] = lc.ACTIVE  # started with autostart:=true
    seq = lc.Sequencer(NODES, sm.get_state, sm.change)
    assert seq.run(lc.STARTUP).success
    assert ('yumi_sim', 'configure') not in sm.calls and ('yumi_sim', 'activate') not in sm.calls
    sm.calls.clear()
    again = seq.run(lc.STARTUP)
    assert again.success and sm.calls == [] and again.transitions == []
    assert 'nothing to do' in again.message


def test_a_refusal_stops_the_sequence_and_names_the_node_and_its_reason():
    sm = StateMachines(NODES, refuse=('trajectory_generator', 'configure'))
    seq = lc.Sequencer(NODES, sm.get_state, sm.change,
                       reason=lambda node, since: f'configure failed: no model in {node}')
    out = seq.run(lc.STARTUP)
    assert not out.success and out.failed_node == 'trajectory_generator'
    assert sm.calls == [('yumi_sim', 'configure'), ('trajectory_generator', 'configure')]
    assert 'trajectory_generator refused configure (in state unconfigured' in out.message
    assert 'no model in trajectory_generator' in out.message
    assert out.states == {'yumi_sim': lc.INACTIVE, 'trajectory_generator': lc.UNCONFIGURED,
                          'visuomotor_policy': lc.UNKNOWN}  # not reached
    level, message, active = lc.manager_status(seq, lc.Heartbeats(NODES, 4.0))
    assert (level, active) == (lc.ERROR, False) and 'trajectory_generator' in message
    assert lc.node_status(seq, lc.Heartbeats(NODES, 4.0), 'trajectory_generator')[0] == lc.ERROR


def test_a_node_that_does_not_answer_or_cannot_make_the_transition_is_refused():
    sm = StateMachines(NODES)
    sm.states['visuomotor_policy'] = lc.UNKNOWN
    out = lc.Sequencer(NODES, sm.get_state, sm.change).run(lc.STARTUP)
    assert out.failed_node == 'visuomotor_policy' and 'did not answer' in out.message
    sm = StateMachines(NODES)
    sm.states['yumi_sim'] = lc.FINALIZED
    out = lc.Sequencer(NODES, sm.get_state, sm.change).run(lc.STARTUP)
    assert out.failed_node == 'yumi_sim' and 'finalized' in out.message and sm.calls == []
    assert not lc.Sequencer(NODES, sm.get_state, sm.change).run(99).success


def test_node_names_are_checked():
    for bad in ((), ('a', ''), ('a', 'b', 'a')):
        with pytest.raises(ValueError):
            lc.check_node_names(bad)
    assert lc.manager_parameters(NODES, False) == {
        'node_names': '[yumi_sim,trajectory_generator,visuomotor_policy]', 'autostart': False}


def test_heartbeat_reports_a_node_unheard_for_the_timeout_once_reached():
    now = [0.0]
    beats = lc.Heartbeats(NODES, 4.0, clock=lambda: now[0])
    now[0] = 100.0
    assert beats.missing() == {}  # not reached yet: never judged
    beats.expect('yumi_sim')
    beats.beat('yumi_sim', 0, 'active')
    now[0] = 103.9
    assert beats.missing() == {}
    now[0] = 104.5
    assert set(beats.missing()) == {'yumi_sim'} and beats.missing()['yumi_sim'] == 4.5
    beats.beat('yumi_sim', 0, 'active')  # heard again
    assert beats.missing() == {}
    with beats.hold('yumi_sim'):  # a long transition: not judged meanwhile
        now[0] = 200.0
        assert beats.missing() == {}
    now[0] = 203.0
    assert beats.missing() == {}  # judged again from the transition's end
    now[0] = 204.5
    assert set(beats.missing()) == {'yumi_sim'}
    assert lc.Heartbeats(NODES, 0.0).missing() == {}  # timeout 0: off


def test_manager_status_levels():
    sm = StateMachines(NODES)
    seq = lc.Sequencer(NODES, sm.get_state, sm.change)
    now = [0.0]
    beats = lc.Heartbeats(NODES, 4.0, clock=lambda: now[0])
    assert lc.manager_status(seq, beats)[0] == lc.WARN  # nothing started
    seq.run(lc.STARTUP)
    for n in NODES:
        beats.expect(n)
        beats.beat(n, 0, 'active')
    assert lc.manager_status(seq, beats) == (lc.OK, 'active: 3 nodes active', True)
    now[0] = 10.0
    for n in NODES[:2]:
        beats.beat(n, 0, 'active')
    level, message, active = lc.manager_status(seq, beats)
    assert (level, active) == (lc.ERROR, False)
    assert message == 'no heartbeat from visuomotor_policy (10.0 s): dead or unresponsive'
    assert lc.node_status(seq, beats, 'visuomotor_policy')[0] == lc.ERROR
    assert lc.node_status(seq, beats, 'yumi_sim') == (lc.OK, 'yumi_sim: active')
