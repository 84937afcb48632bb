"""latent_policy_common.peers against real yumi_sim and trajectory_generator processes: numpy
in and out with the contract's shapes, chunked requests giving the same numbers as one, a
non-OK status raised as PeerError with the peer's reason, a missing peer as
PeerUnavailableError, and the timeout a node's live peer_timeout sets."""
from __future__ import annotations

import threading

import numpy as np
import pytest

pytestmark = pytest.mark.graph


@pytest.fixture
def peer_node(ros_domain_id):
    """An rclpy node in namespace /p spun by a background multi-threaded executor (a peer call
    blocks its thread, as in a node's callback)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    node = rclpy.create_node('peers_test', namespace='/p', context=ctx)
    executor = MultiThreadedExecutor(num_threads=2, context=ctx)
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    yield node
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spin.join(5.0)


def test_generator_and_simulator_round_trip(launch, peer_node, tiny_models):
    from latent_policy_common import contracts
    from latent_policy_common.peers import GeneratorPeer, PeerError, SimulatorPeer
    launch('yumi_sim_bridge', 'yumi_sim', namespace='/p')
    launch('generative_models', 'trajectory_generator',
           params={'models_dir': str(tiny_models)}, namespace='/p')
    generator, simulator = GeneratorPeer(peer_node, 60.0), SimulatorPeer(peer_node, 60.0)
    for peer in (generator, simulator):
        for caller in peer.callers.values():
            caller.wait(60.0)

    info = generator.select('VAE1')
    assert (info.model_id, int(info.latent_dim)) == ('VAE1', 2)
    latents = np.random.default_rng(0).standard_normal((5, 2)).astype(np.float32)
    trajectories = generator.generate(latents, model_id='VAE1')
    assert trajectories.shape == (5, *contracts.TRAJECTORY_SHAPE)
    assert trajectories.dtype == np.float32
    # 3 requests of at most 2 latents (a batch's size moves torch's float sums in the last bit)
    assert np.allclose(generator.generate(latents, chunk=2), trajectories, rtol=0, atol=1e-6)

    images, task_states = simulator.reset_scenes([1, 2, 3], render=True)
    assert images is not None and images.dtype == np.uint8
    assert images.shape[0] == 3 and images.shape[3] == 3
    assert task_states.shape == (3, 3) and task_states.dtype == np.float64
    no_images, again = simulator.reset_scenes([1, 2, 3], render=False)
    assert no_images is None and np.array_equal(again, task_states)
    scene = simulator.reset_scene(2)
    assert scene.image.shape == images.shape[1:]
    assert np.allclose(scene.task_state, task_states[1])

    out = simulator.execute(trajectories[:3], task_states)
    assert out.end_states.shape == (3, contracts.END_STATE_DIM)
    assert out.rewards.shape == (3,) and np.all((out.rewards >= 0) & (out.rewards <= 1))
    assert out.success.shape == (3,) and out.success.dtype == bool
    chunked = simulator.execute(trajectories[:3], task_states, chunk=2)
    assert np.array_equal(chunked.end_states, out.end_states)
    assert np.array_equal(chunked.rewards, out.rewards)
    current = simulator.execute(trajectories, chunk=4)  # no task states: the current scene
    assert current.end_states.shape == (5, contracts.END_STATE_DIM)
    assert np.array_equal(current.end_states[:3], out.end_states)  # same home pose, same motion

    # Non-OK statuses: the peer, the service and the peer's own reason.
    with pytest.raises(PeerError, match=r'^trajectory_generator refused /p/select_model: ') as e:
        generator.select('NO_SUCH_MODEL')
    assert e.value.reason and e.value.status != 0 and e.value.reason in str(e.value)
    with pytest.raises(PeerError, match=r'generate_trajectories: .*latent') as e:
        generator.generate(np.zeros((2, 3), np.float32))  # N_alpha is 2
    with pytest.raises(PeerError, match=r'^yumi_sim refused /p/execute_trajectories: ') as e:
        simulator.execute(np.zeros((2, 7, 78), np.float32))  # 79 steps make a trajectory
    assert e.value.peer == 'yumi_sim' and e.value.service == '/p/execute_trajectories'
    assert 'values do not make 2 trajectories' in e.value.reason
    with pytest.raises(PeerError, match='no seeds given'):
        simulator.reset_scenes([], render=False)


def test_a_missing_peer_is_unavailable_and_the_timeout_is_live(peer_node):
    from latent_policy_common.peers import PeerUnavailableError, SimulatorPeer
    simulator = SimulatorPeer(peer_node, 60.0, calls=('execute_trajectories',))
    assert list(simulator.callers) == ['execute_trajectories']
    simulator.timeout = 0.5  # what a node's peer_timeout parameter does at run time
    assert simulator.timeout == 0.5 and simulator.callers['execute_trajectories'].timeout == 0.5
    with pytest.raises(PeerUnavailableError, match='execute_trajectories is not available'):
        simulator.execute(np.zeros((1, 7, 79), np.float32))
    with pytest.raises(RuntimeError, match='without reset_scene'):
        simulator.reset_scene(1)
    with pytest.raises(ValueError, match='not'):
        SimulatorPeer(peer_node, 1.0, calls=('generate_trajectories',))
