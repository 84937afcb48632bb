"""The commander's own tasks on a real graph (the campaign's and deploy's tests drive the rest):
lifecycle up and down of a managed node started with autostart off, a transition the node
refuses, select_model answering in plain Python and GoalFailed with the node's reason."""
from __future__ import annotations

import pytest

from latent_policy_commander.commander import SELECT_MODEL, Commander, GoalFailed
from latent_policy_commander.graph import Graph


def test_lifecycle_and_select_model(ros_domain_id, tiny_models, tmp_path):
    g = Graph('cmd', ros_domain_id, tmp_path / 'logs')
    try:
        g.add('trajectory_generator', 'generative_models', 'trajectory_generator',
              {'autostart': False, 'models_dir': str(tiny_models)})
        cmd = Commander(g)
        cmd.wait_for_lifecycle(['trajectory_generator'], 60.0)
        assert cmd.lifecycle_state('trajectory_generator') == 'unconfigured'
        seen = []
        cmd.lifecycle_up(['trajectory_generator'], lambda *t: seen.append(t))
        assert seen == [('trajectory_generator', 'unconfigured', 'configure', 'inactive'),
                        ('trajectory_generator', 'inactive', 'activate', 'active')]
        with pytest.raises(RuntimeError, match='transition configure failed in state active'):
            cmd.transition('trajectory_generator', 'configure')  # not a transition of 'active'
        cmd.wait_until_ready(SELECT_MODEL, 60.0)
        info = cmd.select_model('VAE1')
        assert info['model_id'] == 'VAE1' and info['family'] == 'vae'
        assert info['latent_dim'] >= 1 and info['prior'] == 'normal'
        with pytest.raises(GoalFailed) as e:
            cmd.select_model('VAE77')
        assert e.value.task == SELECT_MODEL and e.value.message
        cmd.lifecycle_down(['trajectory_generator'])
        assert cmd.lifecycle_state('trajectory_generator') == 'unconfigured'
        assert g.procs['trajectory_generator'].alive()
    finally:
        g.close()
