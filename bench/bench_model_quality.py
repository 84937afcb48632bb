"""Quality of a campaign's trained generative models, with the simulator's batched execution.

    python bench/bench_model_quality.py runs/quick [--samples 10000]

For every model of <campaign>/models/: the VAE reconstruction error on the demonstrations
(mean squared error per element, (rad/s)^2), and the fraction of prior samples whose executed
end state lands on the task patch (x, y inside the 25 x 30 cm patch, within 2 cm of the grasp
height, pointing down within 0.2 rad) next to the same fraction for the demonstrations.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np


def on_patch(end_states: np.ndarray) -> np.ndarray:
    from latent_policy_common import contracts as c
    x, y, z, roll, pitch = (end_states[:, i] for i in range(5))
    return ((x >= c.TASK_LOW[0]) & (x <= c.TASK_HIGH[0]) & (y >= c.TASK_LOW[1]) &
            (y <= c.TASK_HIGH[1]) & (np.abs(z - (c.TABLE_TOP_Z + c.GRASP_HEIGHT)) < 0.02) &
            (np.abs(roll) < 0.2) & (np.abs(pitch) < 0.2))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('campaign')
    ap.add_argument('--samples', type=int, default=10000)
    args = ap.parse_args()
    import torch
    torch.set_num_threads(1)
    from generative_models.registry import list_models, load_model
    from latent_policy_common.dataset import load_dataset
    from yumi_sim_bridge.simulator import YumiSim
    folder = Path(args.campaign)
    ds = load_dataset(folder / 'dataset')
    with YumiSim() as sim:
        demo = on_patch(sim.execute(ds.trajectories, ds.goals).end_states).mean()
        print(f'demonstrations ({len(ds)}): {demo:.1%} of end states on the patch')
        print(f'{"model":>6} {"family":>8} {"N_a":>3} {"recon MSE":>10} {"on patch":>9}')
        for entry in list_models(folder / 'models'):
            model = load_model(folder / 'models' / entry['model_id'])
            z = model.sample_prior(args.samples, 0)
            ends = sim.execute(model.generate(z), np.tile(ds.goals[:1], (args.samples, 1)),
                               check_table=False).end_states
            recon = (f'{np.mean((model.reconstruct(ds.trajectories) - ds.trajectories) ** 2):.3e}'
                     if model.family == 'vae' else '-')
            print(f'{model.model_id:>6} {model.family:>8} {model.latent_dim:>3} {recon:>10} '
                  f'{on_patch(ends).mean():>9.1%}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
