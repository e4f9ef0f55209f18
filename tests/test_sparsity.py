"""The GA's prior toward few entries where a frame leaves a region's FAPs open (issue 23): a brows-only raise
is no longer met by a raise plus a frown that cancel, and a frame that sends everything is fitted as before."""

from __future__ import annotations

import numpy as np
import pytest

import fapstream
from fapstream.mpeg4.fapfile import FapFrame
from fapstream.mpeg4.motion import FapToMotion
from fapstream.solvers.base import make_solver

FROWN = ("anger_low", "anger_high", "angry_disgust", "disgust_high", "fear_low", "fear_high", "sadness_high")


def _frame(values: dict[int, int]) -> FapFrame:
    mask = np.zeros(68, bool)
    vals = np.zeros(68)
    for n, v in values.items():
        mask[n - 1], vals[n - 1] = True, v
    return FapFrame(number=0, mask=mask, values=vals)


def test_open_share_counts_the_unsent_components(default_bank):
    solver = make_solver("ga", default_bank)
    conv = FapToMotion(default_bank.fp_ids, default_bank.fapu, used=range(31, 37))
    t = conv(_frame({31: 200, 32: 200, 33: 250, 34: 250, 35: 200, 36: 200}))
    prob = solver.problem(t, t.mask)
    names = solver.bank.region_names
    brows = [names.index("brow_left"), names.index("brow_right")]
    # raises sent, squeezes (FAPs 37, 38) not: part of each brow region is open (its share by membership)
    assert np.all((prob.open_share[brows] > 0.2) & (prob.open_share[brows] < 0.8))
    every = FapToMotion(default_bank.fp_ids, default_bank.fapu)
    t = every(_frame({n: 10 for n in range(3, 69)}))
    assert np.allclose(solver.problem(t, t.mask).open_share, 0.0)


def test_a_frame_that_sends_everything_is_fitted_as_without_the_prior(default_bank):
    every = FapToMotion(default_bank.fp_ids, default_bank.fapu)
    t = every(_frame({n: 40 * ((n % 5) - 2) for n in range(3, 48)}))
    a = make_solver("ga", default_bank, seed=3).solve(t)
    b = make_solver("ga", default_bank, seed=3, sparsity=0.0).solve(t)
    assert np.array_equal(a.weights, b.weights)


@pytest.mark.slow
def test_a_brow_raise_is_not_a_raise_plus_a_frown(default_bank):
    def frown(**options):
        frames = list(fapstream.solve("samples/surprise.fap", bank=default_bank, frames="25:26", **options))
        w, labels = frames[0].weights, frames[0].labels
        return sum(max(w[0, labels.index(n)], 0.0) for n in FROWN)  # the left brow region's frowns
    assert frown() < 0.8
    assert frown(solver_options={"sparsity": 0.0}) > 2.0  # what the prior prevents: frowns stacked on raises
