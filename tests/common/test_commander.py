"""The commander's own tasks on a real graph (the campaign's and deploy's tests drive the rest):
lifecycle up and down of a managed node started with autostart off, through the graph's
lifecycle_manager, a STARTUP the manager refuses (GoalFailed naming the node), select_model
answering in plain Python and GoalFailed with the node's reason."""
from __future__ import annotations

import pytest

from latent_policy_lifecycle import lifecycle as lc

# Starts node processes (graph); the commander imports rclpy, so a ROS-free run skips this module.
pytestmark = pytest.mark.graph
commander = pytest.importorskip('latent_policy_commander.commander', exc_type=ImportError)
LIFECYCLE, LIFECYCLE_REFUSED, SELECT_MODEL = (commander.LIFECYCLE, commander.LIFECYCLE_REFUSED,
                                              commander.SELECT_MODEL)
Commander, GoalFailed, Graph = commander.Commander, commander.GoalFailed, commander.Graph

GENERATOR = 'trajectory_generator'


def test_lifecycle_and_select_model(ros_domain_id, tiny_models, tmp_path):
    g = Graph('cmd', ros_domain_id, tmp_path / 'logs')
    try:
        g.add(GENERATOR, 'generative_models', GENERATOR,
              {'autostart': False, 'models_dir': str(tiny_models)})
        g.add(lc.MANAGER, lc.PACKAGE, lc.MANAGER, lc.manager_parameters([GENERATOR], False))
        cmd = Commander(g)
        cmd.wait_until_ready(LIFECYCLE, 120.0)
        seen: list[str] = []
        up = cmd.lifecycle_up(on_transition=seen.append)
        assert up == seen == [f'{GENERATOR}: unconfigured --configure--> inactive',
                              f'{GENERATOR}: inactive --activate--> active']
        assert cmd.lifecycle_up() == []  # done transitions are skipped
        cmd.wait_until_ready(SELECT_MODEL, 60.0)
        info = cmd.select_model('VAE1')
        assert info['model_id'] == 'VAE1' and info['family'] == 'vae'
        assert info['latent_dim'] >= 1 and info['prior'] == 'normal'
        with pytest.raises(GoalFailed) as e:
            cmd.select_model('VAE77')
        assert e.value.task == SELECT_MODEL and e.value.message
        down = cmd.lifecycle_down()
        assert [t.rsplit(' ', 1)[1] for t in down] == ['inactive', 'unconfigured', 'finalized']
        # A finalized node cannot be configured again: the manager refuses, naming it.
        with pytest.raises(GoalFailed) as e:
            cmd.lifecycle_up(timeout=60.0)
        assert (e.value.task, e.value.status, e.value.node) == (
            LIFECYCLE, LIFECYCLE_REFUSED, GENERATOR)
        assert f'{GENERATOR} is finalized: configure cannot be made from there' in e.value.message
        assert g.procs[lc.MANAGER].alive()
    finally:
        g.close()
