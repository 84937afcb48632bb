"""Bag write and read rates of the crash-safe split MCAP writer (latent_policy_common.bags).

    python bench/bench_bags.py [--images 300] [--episodes 2000]

Writes 640x480 rgb8 images and Episode messages (128x128 image + 7x79 trajectory, as the
em_trainer publishes them) as raw CDR, the way bag_recorder does, then reads and decodes them
back with rosbags.  Prints MB/s and messages/s.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys
import tempfile
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--images', type=int, default=300)
    ap.add_argument('--episodes', type=int, default=2000)
    args = ap.parse_args()
    from rclpy.serialization import serialize_message

    from latent_policy_common import conversions as cv
    from latent_policy_common.bags import SplitBagWriter, read_bag
    from latent_policy_msgs.msg import Episode
    rng = np.random.default_rng(0)
    img = cv.image_to_msg(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8))
    ep = Episode(reward=0.5)
    cv.image_to_msg(rng.integers(0, 255, (128, 128, 3), dtype=np.uint8), msg=ep.observation)
    cv.tensor_to_msg(rng.normal(size=(7, 79)).astype(np.float32), ep.trajectory)
    payloads = {'/camera/image_raw': (serialize_message(img), args.images,
                                      'sensor_msgs/msg/Image'),
                '/episodes': (serialize_message(ep), args.episodes,
                              'latent_policy_msgs/msg/Episode')}
    tmp = Path(tempfile.mkdtemp(prefix='bench_bags.'))
    try:
        for topic, (data, n, msgtype) in payloads.items():
            path = tmp / topic.strip('/').replace('/', '_')
            t0 = time.perf_counter()
            with SplitBagWriter(path) as w:
                w.add_topic(topic, msgtype)
                for i in range(n):
                    w.write(topic, i * 1000, data)
                    if i % 500 == 499:
                        w.flush()
            dt_w = time.perf_counter() - t0
            size = sum(f.stat().st_size for f in path.glob('*.mcap'))
            t0 = time.perf_counter()
            count = sum(1 for _ in read_bag(path))
            dt_r = time.perf_counter() - t0
            assert count == n
            print(f'{topic:>18}: {n} x {len(data) / 1e3:.1f} kB  write {size / 1e6 / dt_w:7.0f} '
                  f'MB/s ({n / dt_w:,.0f} msg/s)  read+decode {size / 1e6 / dt_r:7.0f} MB/s '
                  f'({n / dt_r:,.0f} msg/s)')
    finally:
        shutil.rmtree(tmp)
    return 0


if __name__ == '__main__':
    sys.exit(main())
