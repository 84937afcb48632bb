"""L3's train/test split: the affine map is fitted on the l3_train points
only and its MSE measured on the held-out rest (Section 5.2.2: 350 of 500 points for the fit).

Known answer: every neighbourhood is exactly affine on its training points, and the held-out
points sit off that map by a constant offset per component.  The correct L3 is then the mean of
the squared offsets over the N_s components; a fit on all 500 points absorbs part of the offset
(and a test MSE over all points dilutes it), so both give a different figure.
"""
from __future__ import annotations

import numpy as np
import pytest

from evaluator import metrics as M
from latent_policy_common import contracts
from latent_policy_common.seeding import rng_for

LATENT_DIM = 3
# Offsets of the held-out points on the metric components (x, y, yaw) ...
TEST_OFFSETS = (0.3, -0.1, 0.0)
# ... and on a component L3 does not use (must not enter the figure).
OFF_METRIC_OFFSET = 5.0


def _neighbourhoods(settings: M.EvaluationSettings):
    rng = np.random.default_rng(11)
    a = rng.normal(size=(contracts.END_STATE_DIM, LATENT_DIM))
    b = rng.normal(size=contracts.END_STATE_DIM)
    comps = list(settings.components)
    other = next(c for c in range(contracts.END_STATE_DIM) if c not in comps)
    out = {}
    for i in range(settings.l3_anchors):
        anchor = rng.uniform(-1.0, 1.0, LATENT_DIM)
        lat = M.sample_ball(anchor, settings.l3_epsilon, settings.l3_points, rng)
        es = lat @ a.T + b
        # The documented split: rng_for(seed, 'l3_split', i).permutation(P); test = the rest.
        test = rng_for(settings.seed, 'l3_split', i).permutation(settings.l3_points)[
            settings.l3_train:]
        for c, off in zip(comps, TEST_OFFSETS):
            es[test, c] += off
        es[test, other] += OFF_METRIC_OFFSET
        out[i] = (lat, es)
    return out


@pytest.mark.parametrize('seed', [0, 5])
def test_l3_fits_on_the_training_points_and_scores_the_held_out_ones(seed):
    settings = M.EvaluationSettings(seed=seed, measures=('l3',), l3_anchors=3)
    assert (settings.l3_points, settings.l3_train) == (500, 350)  # the paper's split
    res = M.local_linearity(_neighbourhoods(settings), settings)
    want = float(np.mean(np.square(TEST_OFFSETS)))
    assert res.per_anchor_mse == pytest.approx([want] * 3, rel=1e-9)
    assert res.l3_mse == pytest.approx(want, rel=1e-9)
    assert res.l3_rmse_x1000 == pytest.approx(1000.0 * np.sqrt(want), rel=1e-9)


def test_affine_test_mse_uses_only_the_training_rows_for_the_fit():
    """The same known answer one level down, on the helper the measure calls."""
    rng = np.random.default_rng(4)
    x = rng.normal(size=(500, 2))
    y = np.stack([x @ [1.0, -2.0] + 0.5, 3.0 * x[:, 1]], axis=1)
    order = rng.permutation(500)
    train, test = order[:350], order[350:]
    y[test, 0] += 0.2
    assert M.affine_test_mse(x, y, train, test) == pytest.approx(0.02, rel=1e-9)
    # Train and test rows interleaved in the arrays: the fit must not see the test rows.
    assert M.affine_test_mse(x, y, np.sort(train), np.sort(test)) == pytest.approx(0.02,
                                                                                   rel=1e-9)


# --- input checks of local_linearity (found by make mutation: no test reached them) ----------
def test_l3_rejects_neighbourhoods_that_do_not_match_the_settings():
    settings = M.EvaluationSettings(measures=('l3',), l3_anchors=8, l3_points=20, l3_train=14)
    hoods = _neighbourhoods(settings)
    with pytest.raises(ValueError, match=r'missing \[1, 2, 3, 4, 5\], unexpected \[9\]'):
        M.local_linearity({0: hoods[0], 9: hoods[1]}, settings)
    short = dict(hoods)
    short[3] = (hoods[3][0][:19], hoods[3][1][:19])
    with pytest.raises(ValueError, match='L3 anchor 3: expected 20 points, got 19 latents'):
        M.local_linearity(short, settings)
    lat, es = hoods[3]  # too many latents, too few or too many end states: each refused
    for bad in ((np.concatenate([lat, lat[:1]]), es), (lat[:19], es), (lat, es[:19]),
                (lat, np.concatenate([es, es[:1]]))):
        with pytest.raises(ValueError, match='L3 anchor 3: expected 20 points'):
            M.local_linearity({**hoods, 3: bad}, settings)
    # l3_train = Na + 1 determines the affine map exactly; Na does not.
    exact = M.EvaluationSettings(measures=('l3',), l3_anchors=2, l3_points=20,
                                 l3_train=LATENT_DIM + 1)
    assert M.local_linearity(_neighbourhoods(exact), exact).l3_mse >= 0.0
    under = M.EvaluationSettings(measures=('l3',), l3_anchors=2, l3_points=20,
                                 l3_train=LATENT_DIM)
    with pytest.raises(ValueError, match='cannot fit an affine map of 3 latent dims'):
        M.local_linearity(_neighbourhoods(under), under)
