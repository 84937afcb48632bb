"""The synthetic environment used by the EM tests and benchmark keeps the data contracts."""
from __future__ import annotations

import numpy as np

from em_trainer.environment import Environment
from em_trainer.synthetic import SyntheticEnvironment, render_scenes
from latent_policy_common import contracts


def test_reset_is_seeded_and_in_the_patch():
    env = SyntheticEnvironment()
    assert isinstance(env, Environment)
    seeds = np.arange(50, dtype=np.uint64)
    img, z = env.reset(seeds, True)
    img2, z2 = env.reset(seeds, True)
    assert np.array_equal(img, img2) and np.array_equal(z, z2)
    assert img.shape == (50, 64, 64, 3) and img.dtype == np.uint8
    assert np.all(z >= contracts.TASK_LOW) and np.all(z <= contracts.TASK_HIGH)
    assert env.reset(seeds, False)[0] is None


def test_image_encodes_position_and_yaw():
    z = np.array([[0.25, -0.25, 0.0], [0.40, -0.05, 0.0], [0.25, -0.25, 1.2]])
    img = render_scenes(z, 64).astype(int)
    assert np.abs(img[0] - img[1]).sum() > 0 and np.abs(img[0] - img[2]).sum() > 0
    # the blob's colour centroid moves with x (rows) and y (columns)
    blob = [np.argwhere(i[..., 1] > 150).mean(0) for i in img[:2]]  # green at yaw 0
    assert blob[1][0] > blob[0][0] + 20 and blob[1][1] > blob[0][1] + 20


def test_generate_and_execute_contracts():
    env = SyntheticEnvironment(latent_dim=3, prior=contracts.PRIOR_UNIFORM)
    rng = np.random.default_rng(0)
    a = contracts.sample_prior(contracts.PRIOR_UNIFORM, 200, 3, rng)
    traj = env.generate(a)
    assert traj.shape == (200, 7, 79) and traj.dtype == np.float32
    assert np.all(np.abs(traj) <= contracts.JOINT_VELOCITY_LIMIT[None, :, None])
    assert np.all(traj[:, :, 60:] == 0.0)  # zero-padded tail
    _, z = env.reset(np.arange(200, dtype=np.uint64), False)
    end, r, s = env.execute(traj, z)
    assert end.shape == (200, 6) and np.all((r >= 0) & (r <= 1)) and s.dtype == bool
    # home (zero trajectory) is the patch centre; a perfect hit scores 1
    centre = 0.5 * (contracts.TASK_LOW + contracts.TASK_HIGH)
    end0, r0, s0 = env.execute(np.zeros((1, 7, 79), np.float32), centre[None])
    np.testing.assert_allclose(end0[0, [0, 1, 5]], centre, atol=1e-12)
    assert r0[0] == 1.0 and s0[0]
