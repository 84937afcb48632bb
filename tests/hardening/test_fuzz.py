"""Property-based fuzz of every service, action and input topic of the graph (issue 14).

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

from hardening_tools import FLOATS, FUZZ, HOSTILE_STRINGS, UINT32, rss_mb
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from latent_policy_common import contracts

CALL_LIMIT = 20.0  # s: no single request may take longer (the slowest valid one takes ~2 s)
MEMORY_BOUND = 150.0  # MB a node may keep after its fuzz run


class Tally:
    """requests / errors answered / hangs / crashes per endpoint, printed by each test."""

    def __init__(self):
        self.c = Counter()

    def add(self, endpoint, what):
        self.c[endpoint, what] += 1

    def report(self):
        names = sorted({e for e, _ in self.c})
        for e in names:
            n = {k: self.c[e, k] for k in ('requests', 'errors', 'ok', 'hangs', 'crashes')}
            print(f'FUZZ {e}: ' + ' '.join(f'{k}={v}' for k, v in n.items()))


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
    assert time.monotonic() - t0 < CALL_LIMIT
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
    dim = draw(st.one_of(st.just(2), st.sampled_from([0, 1, 3]), UINT32))
    n = draw(st.one_of(st.integers(1, 8), st.sampled_from([0, 4097]), UINT32))
    if draw(st.booleans()) and dim == 2 and n <= 8:
        count = n * dim  # consistent sizes: valid unless a value is not finite / too large
    else:
        count = draw(st.integers(0, 24))
    values = draw(st.lists(st.one_of(st.floats(-3, 3, width=32), FLOATS), min_size=count,
                           max_size=count))
    model_id = draw(st.one_of(st.sampled_from(['', 'VAE1']), HOSTILE_STRINGS))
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
        ros_client.wait_for_service(cl, 60.0, proc=proc)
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
