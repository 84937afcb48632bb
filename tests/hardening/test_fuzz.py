"""Property-based fuzz of every service, action and input topic of the graph.

Each test starts the real node processes once and lets hypothesis draw requests for them
(bounded example counts, derandomized: the suite is reproducible and stays under about two
minutes): malformed shapes, non-finite and extreme numbers, huge counts, hostile strings and
paths.  For every request: an answer within the per-call limit, never STATUS_INTERNAL_ERROR,
an error status with a message for every invalid request, a plausible answer for every valid
one; afterwards the node is alive, still serves a valid request, and its memory is back within
a bound.  Each test prints its tally (requests, errors answered, hangs, crashes) per endpoint.
"""
from __future__ import annotations

from collections import Counter
import math
import os
from pathlib import Path
import time

from hardening_tools import FLOATS, FUZZ, HOSTILE_STRINGS, STARTUP, UINT32, rss_mb, run_goal
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from latent_policy_common import contracts

# s: no single request may take longer.  The slowest valid one (a physics execution) takes
# about 0.15 s on an idle core; the limit is generous because the 2-core machine is shared.
CALL_LIMIT = 60.0
MEMORY_BOUND = 150.0  # MB a node may keep after its fuzz run


class Tally:
    """requests / errors answered / hangs / crashes per endpoint, printed by each test."""

    def __init__(self):
        self.c = Counter()
        self.slowest = Counter()

    def add(self, endpoint, what):
        self.c[endpoint, what] += 1

    def took(self, endpoint, seconds):
        self.slowest[endpoint] = max(self.slowest[endpoint], seconds)

    def report(self):
        names = sorted({e for e, _ in self.c})
        for e in names:
            n = {k: self.c[e, k] for k in ('requests', 'errors', 'ok', 'hangs', 'crashes')}
            print(f'FUZZ {e}: ' + ' '.join(f'{k}={v}' for k, v in n.items())
                  + f' slowest={self.slowest[e]:.2f}s')


def _call(ros_client, tally, name, client, req, proc):
    tally.add(name, 'requests')
    t0 = time.monotonic()
    try:
        resp = ros_client.call(client, req, timeout=CALL_LIMIT)
    except TimeoutError:
        tally.add(name, 'hangs')
        if not proc.alive():
            tally.add(name, 'crashes')
        raise AssertionError(f'{name}: no answer within {CALL_LIMIT} s to {req!r:.300}')
    tally.took(name, time.monotonic() - t0)
    return resp


def _check_status(tally, name, resp, valid: bool | None):
    """Never INTERNAL; an error has a message; a request known valid gets OK (None = unsure)."""
    R = type(resp)
    assert resp.status != R.STATUS_INTERNAL_ERROR, f'{name}: INTERNAL_ERROR {resp.message}'
    if resp.status != R.STATUS_OK:
        tally.add(name, 'errors')
        assert resp.message, f'{name}: error status {resp.status} without a message'
        assert valid is not True, f'{name}: valid request refused: {resp.message}'
    else:
        tally.add(name, 'ok')
        assert valid is not False, f'{name}: invalid request answered OK'


# --- trajectory_generator -------------------------------------------------------------------
def _is_model(models, key: str) -> bool:
    """The oracle: does ``key`` name VAE1 or GAN1 inside ``models``?"""
    if key == '':
        return True  # '' asks for the model being served
    if '\x00' in key or any(len(c.encode()) > 255 for c in key.split('/')):
        return False
    p = Path(os.path.realpath(Path(models) / key))
    return p.parent == Path(os.path.realpath(models)) and p.name in ('VAE1', 'GAN1')


def _f32(values) -> list[float]:
    with np.errstate(over='ignore', invalid='ignore'):
        return np.asarray(values, np.float32).tolist()


@st.composite
def generate_requests(draw):
    """A well-formed request for a 2-dim model with up to two aspects broken."""
    broken = draw(st.sets(st.sampled_from(['dim', 'n', 'count', 'values', 'model']),
                          max_size=2))
    dim = draw(st.one_of(st.sampled_from([0, 1, 3]), UINT32)) if 'dim' in broken else 2
    n = (draw(st.one_of(st.sampled_from([0, 4097]), UINT32)) if 'n' in broken
         else draw(st.integers(1, 8)))
    count = (draw(st.integers(0, 24)) if 'count' in broken or n > 8 or dim > 3
             else n * dim)
    values = draw(st.lists(st.floats(-3, 3, width=32), min_size=count, max_size=count))
    if 'values' in broken and count:
        for i in draw(st.lists(st.integers(0, count - 1), min_size=1, max_size=4)):
            values[i] = draw(FLOATS)
    model_id = (draw(HOSTILE_STRINGS) if 'model' in broken
                else draw(st.sampled_from(['', 'VAE1'])))
    return model_id, n, dim, values


def test_fuzz_trajectory_generator(launch, ros_client, tiny_models):
    from std_msgs.msg import Float32MultiArray

    from latent_policy_msgs.srv import GenerateTrajectories, SelectModel
    proc = launch('generative_models', 'trajectory_generator',
                  params={'models_dir': str(tiny_models), 'model': 'VAE1',
                          'max_latents': 4096}, namespace='/fz')
    node = ros_client.node
    gen = node.create_client(GenerateTrajectories, '/fz/generate_trajectories')
    sel = node.create_client(SelectModel, '/fz/select_model')
    for cl in (gen, sel):
        ros_client.wait_for_service(cl, STARTUP, proc=proc)
    pub = node.create_publisher(Float32MultiArray, '/fz/latent_action', 10)
    tally = Tally()
    ok = GenerateTrajectories.Request(model_id='VAE1', num_latents=1, latent_dim=2,
                                      latents=[0.0, 0.0])
    assert _call(ros_client, tally, 'warmup', gen, ok, proc).status == 0
    rss0 = rss_mb(proc.pid)

    @settings(FUZZ, max_examples=60)
    @given(generate_requests())
    def fuzz_generate(args):
        model_id, n, dim, values = args
        req = GenerateTrajectories.Request(model_id=model_id, num_latents=n, latent_dim=dim,
                                           latents=_f32(values))
        resp = _call(ros_client, tally, 'generate_trajectories', gen, req, proc)
        shape_ok = (model_id in ('', 'VAE1') and dim == 2 and 1 <= n <= 4096
                    and len(values) == n * dim)
        finite = all(math.isfinite(v) for v in _f32(values))
        big = any(abs(v) > 1e3 for v in values if math.isfinite(v))
        valid = False if not (shape_ok and finite) else (None if big else True)
        _check_status(tally, 'generate_trajectories', resp, valid)
        if resp.status == 0:
            out = np.asarray(resp.trajectories, np.float32)
            assert out.size == n * contracts.TRAJECTORY_DIM and np.all(np.isfinite(out))
            assert (resp.num_trajectories, resp.num_joints, resp.num_steps) == (n, 7, 79)

    @settings(FUZZ, max_examples=30)
    @given(st.one_of(st.sampled_from(['VAE1', 'GAN1', './VAE1', 'VAE1/../GAN1']),
                     HOSTILE_STRINGS))
    def fuzz_select(key):
        resp = _call(ros_client, tally, 'select_model', sel, SelectModel.Request(model_id=key),
                     proc)
        _check_status(tally, 'select_model', resp, _is_model(tiny_models, key))
        if resp.status == 0:
            assert resp.info.model_id in ('VAE1', 'GAN1')

    @settings(FUZZ, max_examples=30)
    @given(st.lists(FLOATS, max_size=40))
    def fuzz_latent_topic(values):
        tally.add('latent_action (topic)', 'requests')
        pub.publish(Float32MultiArray(data=_f32(values)))

    fuzz_generate()
    fuzz_select()
    fuzz_latent_topic()
    assert _call(ros_client, tally, 'select_model', sel,
                 SelectModel.Request(model_id='VAE1'), proc).status == 0
    assert _call(ros_client, tally, 'after', gen, ok, proc).status == 0
    assert proc.alive()
    grown = rss_mb(proc.pid) - rss0
    tally.report()
    print(f'FUZZ trajectory_generator: memory {rss0:.0f} MB -> +{grown:.0f} MB')
    assert grown < MEMORY_BOUND


# --- yumi_sim --------------------------------------------------------------------------------
SIDE = st.one_of(st.sampled_from([0, 1, 8, 32, 4096, 4097, 1025]), UINT32)
SEED = st.one_of(st.sampled_from([0, 1, 2 ** 63, 2 ** 64 - 1]), st.integers(0, 2 ** 64 - 1))


def _image_valid(w, h, count=1):
    w, h = w or 128, h or 128
    return (w <= 4096 and h <= 4096 and w * h <= 1 << 20 and count * w * h <= 1 << 22)


@st.composite
def execute_requests(draw):
    """A well-formed request with up to two aspects broken (none: a valid request)."""
    broken = draw(st.sets(st.sampled_from(['n', 'shape', 'count', 'values', 'zs', 'mode',
                                           'motion']), max_size=2))
    mode = draw(HOSTILE_STRINGS if 'mode' in broken
                else st.sampled_from(['', 'kinematic', 'kinematic', 'kinematic', 'physics']))
    n = draw(st.one_of(st.sampled_from([0, 17, 16385]), UINT32) if 'n' in broken
             else st.integers(1, 1 if mode == 'physics' else 2))  # physics: keep it fast
    joints, steps = ((draw(UINT32), draw(UINT32)) if 'shape' in broken else (7, 79))
    # A broken count, or one that fits the (possibly lying) n when that is small.
    count = (draw(st.integers(0, 600)) if 'count' in broken or n > 2
             else n * contracts.TRAJECTORY_DIM)
    values = [draw(st.floats(-0.5, 0.5, width=32))] * count
    if 'values' in broken and count:
        for i in draw(st.lists(st.integers(0, count - 1), min_size=1, max_size=6)):
            values[i] = draw(FLOATS)
    if 'zs' in broken:
        zs = draw(st.lists(st.one_of(st.floats(-2, 2), FLOATS), max_size=9))
    else:
        zs = draw(st.sampled_from([[], [0.3, -0.15, 0.2] * min(n, 2)]))
    as_motion = draw(st.booleans()) if 'motion' in broken else False
    return n, joints, steps, values, zs, mode, as_motion


def test_fuzz_yumi_sim(launch, ros_client):
    from std_srvs.srv import Trigger

    from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene, ResetScenes
    proc = launch('yumi_sim_bridge', 'yumi_sim', params={'motion_realtime': False},
                  namespace='/fs')
    node = ros_client.node
    c = {'reset': node.create_client(ResetScene, '/fs/reset_scene'),
         'resets': node.create_client(ResetScenes, '/fs/reset_scenes'),
         'exec': node.create_client(ExecuteTrajectories, '/fs/execute_trajectories'),
         'camera': node.create_client(Trigger, '/fs/publish_camera')}
    for cl in c.values():
        ros_client.wait_for_service(cl, STARTUP, proc=proc)
    tally = Tally()
    assert _call(ros_client, tally, 'warmup', c['reset'], ResetScene.Request(seed=0),
                 proc).status == 0
    rss0 = rss_mb(proc.pid)

    @settings(FUZZ, max_examples=30)
    @given(SEED, st.booleans(), SIDE, SIDE)
    def fuzz_reset(seed, publish, w, h):
        req = ResetScene.Request(seed=seed, publish_image=publish, image_width=w,
                                 image_height=h)
        resp = _call(ros_client, tally, 'reset_scene', c['reset'], req, proc)
        _check_status(tally, 'reset_scene', resp, _image_valid(w, h))
        if resp.status == 0:
            assert (resp.image.width, resp.image.height) == (w or 128, h or 128)
            z = np.array([resp.task_state.x, resp.task_state.y, resp.task_state.theta])
            assert np.all(z >= contracts.TASK_LOW - 1e-9) and np.all(z <= contracts.TASK_HIGH)

    @settings(FUZZ, max_examples=25)
    @given(st.lists(SEED, max_size=6), st.booleans(), SIDE, SIDE)
    def fuzz_resets(seeds, render, w, h):
        req = ResetScenes.Request(seeds=seeds, render=render, image_width=w, image_height=h)
        resp = _call(ros_client, tally, 'reset_scenes', c['resets'], req, proc)
        valid = bool(seeds) and (not render or _image_valid(w, h, len(seeds))) and (
            w <= 4096 and h <= 4096)
        _check_status(tally, 'reset_scenes', resp, valid)
        if resp.status == 0:
            assert len(resp.task_states) == 3 * len(seeds)
            if render:
                assert len(resp.images) == len(seeds) * (w or 128) * (h or 128) * 3

    @settings(FUZZ, max_examples=50)
    @given(execute_requests())
    def fuzz_execute(args):
        n, joints, steps, values, zs, mode, as_motion = args
        req = ExecuteTrajectories.Request(num_trajectories=n, num_joints=joints,
                                          num_steps=steps, trajectories=_f32(values),
                                          task_states=zs, mode=mode, as_motion=as_motion)
        resp = _call(ros_client, tally, 'execute_trajectories', c['exec'], req, proc)
        z = np.asarray(zs, np.float64).reshape(-1, 3) if len(zs) % 3 == 0 and zs else None
        valid = (1 <= n <= 2 and (joints, steps) == (7, 79) and len(values) == n * 553
                 and all(math.isfinite(v) for v in _f32(values))
                 and mode in ('', 'kinematic', 'physics') and not (as_motion and n != 1)
                 and (not zs or (z is not None and z.shape[0] == n and np.all(np.isfinite(z))
                                 and np.all(z >= contracts.TASK_LOW)
                                 and np.all(z <= contracts.TASK_HIGH))))
        _check_status(tally, 'execute_trajectories', resp, valid)
        if resp.status == 0:
            assert len(resp.end_states) == 6 * n and len(resp.rewards) == n
            assert all(0.0 <= r <= 1.0 for r in resp.rewards)
            assert np.all(np.isfinite(resp.end_states))

    fuzz_reset()
    fuzz_resets()
    fuzz_execute()
    for _ in range(5):
        tally.add('publish_camera', 'requests')
        assert ros_client.call(c['camera'], Trigger.Request(), timeout=CALL_LIMIT).success
    assert _call(ros_client, tally, 'after', c['reset'], ResetScene.Request(seed=3),
                 proc).status == 0
    assert proc.alive()
    grown = rss_mb(proc.pid) - rss0
    tally.report()
    print(f'FUZZ yumi_sim: memory {rss0:.0f} MB -> +{grown:.0f} MB')
    assert grown < MEMORY_BOUND


# --- evaluator and em_trainer (actions) ------------------------------------------------------
def _graph(launch, ros_client, tiny_models, ns, extra):
    launch('yumi_sim_bridge', 'yumi_sim', namespace=ns)
    launch('generative_models', 'trajectory_generator',
           params={'models_dir': str(tiny_models)}, namespace=ns)
    return launch(*extra, namespace=ns)


def some_fields(fields: dict, most: int):
    """1..most goal fields drawn from their strategies (the rest keep a valid base goal)."""
    return st.lists(st.sampled_from(sorted(fields)), min_size=1, max_size=most,
                    unique=True).flatmap(
        lambda keys: st.fixed_dictionaries({k: fields[k] for k in keys}))


EVAL_FIELDS = {
    'mmd_gamma': FLOATS, 'interventions': UINT32, 'samples_per_intervention': UINT32,
    'resamples': UINT32, 'permutations': UINT32, 'significance': FLOATS,
    'intervention_range': FLOATS,
    'l3_anchors': UINT32, 'l3_points': UINT32, 'l3_train': UINT32, 'l3_epsilon': FLOATS,
    'pr_samples': UINT32, 'pr_k': UINT32, 'seed': UINT32,
    'model_id': st.one_of(st.just('VAE1'), HOSTILE_STRINGS),
    'dataset_path': HOSTILE_STRINGS, 'output_dir': HOSTILE_STRINGS,
    'measures': st.lists(st.one_of(st.sampled_from(['dip_dir', 'l3', 'precision_recall']),
                                   HOSTILE_STRINGS), max_size=3),
}
EVAL_BASE = dict(seed=1, samples_per_intervention=20, resamples=1, permutations=20,
                 l3_anchors=2, l3_points=30, l3_train=20, pr_samples=60, measures=['l3'])


def test_fuzz_evaluator_goals(launch, ros_client, tiny_models, demo_dataset, tmp_path):
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import EvaluateModel
    ev = _graph(launch, ros_client, tiny_models, '/fe',
                ('evaluator', 'evaluator', {'results_root': str(tmp_path), 'peer_timeout': 10.0,
                                            'overwrite_results': True}))
    client = ActionClient(ros_client.node, EvaluateModel, '/fe/evaluate_model')
    assert client.wait_for_server(timeout_sec=STARTUP), ev.output()
    tally = Tally()

    def run(fields):
        g = EvaluateModel.Goal(model_id='VAE1', dataset_path=str(demo_dataset))
        for k, v in {**EVAL_BASE, **fields}.items():
            setattr(g, k, v)
        tally.add('evaluate_model', 'requests')
        res, dt, _ = run_goal(ros_client, client, g, CALL_LIMIT)
        tally.took('evaluate_model', dt)
        return res

    assert run({}).status == 0
    rss0 = rss_mb(ev.pid)

    @settings(FUZZ, max_examples=25)
    @given(some_fields(EVAL_FIELDS, 3))
    def fuzz_goal(fields):
        res = run(fields)
        assert res.status != EvaluateModel.Result.STATUS_INTERNAL_ERROR, (fields, res.message)
        if res.status != 0:
            tally.add('evaluate_model', 'errors')
            assert res.message, fields
        else:
            tally.add('evaluate_model', 'ok')
            for k in ('dip', 'dir', 'l3_mse', 'precision', 'recall'):
                v = getattr(res.metrics, k)
                assert math.isnan(v) or math.isfinite(v), (k, v)

    fuzz_goal()
    assert run({}).status == 0 and ev.alive()
    grown = rss_mb(ev.pid) - rss0
    tally.report()
    print(f'FUZZ evaluator: memory {rss0:.0f} MB -> +{grown:.0f} MB')
    assert grown < MEMORY_BOUND


TRAIN_FIELDS = {
    'method': st.one_of(st.sampled_from(['', 'latent', 'trajectory_space']), HOSTILE_STRINGS),
    'model_id': st.one_of(st.just('VAE1'), HOSTILE_STRINGS),
    'seed': UINT32, 'iterations': st.one_of(st.integers(0, 2), UINT32),
    'batch_size': st.one_of(st.integers(0, 5), UINT32), 'reward_target': FLOATS,
    'output_dir': HOSTILE_STRINGS,
    'em_config': st.one_of(st.sampled_from(['', 'tuned']), HOSTILE_STRINGS),
}


def test_fuzz_trainer_goals(launch, ros_client, tiny_models, tmp_path):
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import TrainPolicy
    em = _graph(launch, ros_client, tiny_models, '/ft',
                ('em_trainer', 'em_trainer', {'results_root': str(tmp_path),
                                              'peer_timeout': 10.0}))
    client = ActionClient(ros_client.node, TrainPolicy, '/ft/train_policy')
    assert client.wait_for_server(timeout_sec=STARTUP), em.output()
    tally = Tally()
    k = [0]

    def run(fields):
        k[0] += 1
        g = TrainPolicy.Goal(method='latent', model_id='VAE1', seed=1, iterations=1,
                             batch_size=4, reward_target=0.1, output_dir=f'run{k[0]}')
        for name, v in fields.items():
            setattr(g, name, v)
        tally.add('train_policy', 'requests')
        res, dt, _ = run_goal(ros_client, client, g, CALL_LIMIT)
        tally.took('evaluate_model', dt)
        return res

    assert run({}).status == 0
    rss0 = rss_mb(em.pid)

    @settings(FUZZ, max_examples=20)
    @given(some_fields(TRAIN_FIELDS, 2))
    def fuzz_goal(fields):
        if fields.get('iterations', 1) * fields.get('batch_size', 4) > 16:
            fields['iterations'] = 1 if fields.get('batch_size', 4) <= 16 else 4294967295
        res = run(fields)
        assert res.status != TrainPolicy.Result.STATUS_INTERNAL_ERROR, (fields, res.message)
        if res.status != 0:
            tally.add('train_policy', 'errors')
            assert res.message, fields
        else:
            tally.add('train_policy', 'ok')
            assert all(0.0 <= r <= 1.0 for r in res.mean_rewards)

    fuzz_goal()
    assert run({}).status == 0 and em.alive()
    grown = rss_mb(em.pid) - rss0
    tally.report()
    print(f'FUZZ em_trainer: memory {rss0:.0f} MB -> +{grown:.0f} MB')
    assert grown < MEMORY_BOUND
