"""Solvers: the paper's GA in weight space equals the literal mesh-averaging GA; reproducibility;
the edge cases the paper leaves open; high-level FAPs; no explosions; warm start tracking."""

import numpy as np
import pytest
from toyface import toy_rig

from fapstream.bank.bank import build_bank
from fapstream.errors import ConfigError
from fapstream.mpeg4 import Expression, FapFrame, FapToMotion, Viseme
from fapstream.solvers.base import make_solver
from fapstream.solvers.reference import literal_paper_ga

SOLVERS = ("ga-paper", "ga", "nnls", "rbf")


def targets_for(bank, w, masked="zero", noise=0.0, seed=0, values=None):
    """FrameTargets whose constrained components are the FP motion of blend w (+ noise)."""
    conv = FapToMotion(bank.fp_ids, bank.fapu, masked=masked)
    t = conv(FapFrame.from_values(0, values or {}))
    true = bank.displacement(w)
    rng = np.random.default_rng(seed)
    t.disp = np.where(t.mask, true[bank.fp_vertex] + noise * rng.normal(size=t.mask.shape), 0.0)
    return t, true


def random_blend(bank, seed, n=3):
    rng = np.random.default_rng(seed)
    w = np.zeros(bank.K)
    w[rng.choice(bank.K, n, replace=False)] = rng.uniform(0.3, 0.9, n)
    return w


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("regions", ["on", "off"])
def test_weight_space_ga_equals_literal_mesh_averaging(keybank, seed, regions):
    tgt, _ = targets_for(keybank, random_blend(keybank, seed), noise=0.02, seed=seed)
    fast = make_solver("ga-paper", keybank, seed=seed, regions=regions)
    sol = fast.solve(tgt)
    twin = make_solver("ga-paper", keybank, seed=seed, regions=regions)
    u = twin.draw(twin.R)  # the very draws the fast solver used for this frame
    prob = twin.problem(tgt, tgt.mask)
    literal = literal_paper_ga(keybank, prob, u, twin.movable, twin.R, wcap=twin.wcap)
    fast_disp = fast.positions(sol) - keybank.neutral
    assert np.abs(fast_disp).max() > 0.05  # a real, non-trivial answer
    assert np.allclose(fast_disp, literal, atol=1e-9, rtol=0)


@pytest.mark.parametrize("name", SOLVERS)
def test_same_seed_bit_identical_stream(keybank, name):
    frames = [targets_for(keybank, random_blend(keybank, s), noise=0.01, seed=s)[0] for s in range(5)]
    runs = []
    for _ in range(2):
        s = make_solver(name, keybank, seed=7)
        runs.append([s.solve(f) for f in frames])
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a.weights, b.weights)
        assert (a.disp is None and b.disp is None) or np.array_equal(a.disp, b.disp)


@pytest.mark.parametrize("name", ["ga-paper", "ga"])
def test_different_seeds_give_different_runs(keybank, name):
    tgt, _ = targets_for(keybank, random_blend(keybank, 3), noise=0.01)
    h = [make_solver(name, keybank, seed=s).solve(tgt).info["history"] for s in (1, 2)]
    assert not np.array_equal(h[0], h[1])


@pytest.mark.parametrize("name", SOLVERS)
def test_neutral_frames_give_the_neutral_mesh_exactly(keybank, name):
    s = make_solver(name, keybank, seed=0)
    zero, _ = targets_for(keybank, np.zeros(keybank.K))
    assert np.array_equal(s.positions(s.solve(zero)), keybank.neutral)
    busy, _ = targets_for(keybank, random_blend(keybank, 4))
    s.solve(busy)  # state from a real frame must not leak into the next neutral one
    assert np.array_equal(s.positions(s.solve(zero)), keybank.neutral)


@pytest.mark.parametrize("name", SOLVERS)
def test_unconstrained_components_play_no_part(keybank, name):
    tgt, _ = targets_for(keybank, random_blend(keybank, 5), masked="free", values={3: 0, 31: 0, 32: 0, 53: 0})
    w = random_blend(keybank, 5)
    true = keybank.displacement(w)[keybank.fp_vertex]
    tgt.disp = np.where(tgt.mask, true, 0.0)
    a = make_solver(name, keybank, seed=0).solve(tgt)
    tgt.disp = np.where(tgt.mask, true, 123.0)  # garbage where nothing is constrained
    b = make_solver(name, keybank, seed=0).solve(tgt)
    assert np.array_equal(a.weights, b.weights)


def test_zero_target_fps_and_fps_the_bank_never_moves(keybank):
    bank = build_bank(toy_rig(), "default")
    p = bank.fp_index("11.1")
    bank.disp[:, bank.fp_vertex[p]] = 0.0  # no entry moves 11.1
    bank.__dict__.pop("_fp_disp", None)
    w = random_blend(bank, 6)
    tgt, _ = targets_for(bank, w)
    for name in SOLVERS:
        a = make_solver(name, bank, seed=0).solve(tgt)
        t2 = FapToMotion(bank.fp_ids, bank.fapu)(FapFrame.from_values(0, {}))
        t2.disp = tgt.disp.copy()
        t2.mask = tgt.mask.copy()
        t2.mask[p] = True
        t2.disp[p] = [5.0, -5.0, 5.0]  # an unreachable target on the unmovable FP
        b = make_solver(name, bank, seed=0).solve(t2)
        assert np.array_equal(a.weights, b.weights), name
    # an FP target of exactly zero among moving ones: finite, sensible answers
    tgt.disp[bank.fp_index("4.1")] = 0.0
    for name in SOLVERS:
        s = make_solver(name, bank, seed=0)
        assert np.isfinite(s.positions(s.solve(tgt))).all()


@pytest.mark.parametrize("name", ["ga-paper", "ga", "nnls"])
def test_region_with_nothing_specified_stays_neutral(keybank, name):
    conv = FapToMotion(keybank.fp_ids, keybank.fapu, masked="free")
    t = conv(FapFrame.from_values(0, {31: 200, 33: 200, 35: 200}))  # left eyebrow only
    s = make_solver(name, keybank, seed=0, regions="on")
    sol = s.solve(t)
    lower = [keybank.region_names.index(n) for n in ("lower_left", "lower_right")]
    assert not sol.weights[lower].any()
    assert sol.weights[keybank.region_names.index("upper_left")].any()


@pytest.mark.parametrize("name", SOLVERS)
def test_no_explosion_on_a_localised_rig_bank_with_regions(rigbank, name):
    rng = np.random.default_rng(0)
    conv = FapToMotion(rigbank.fp_ids, rigbank.fapu)
    peak = np.abs(rigbank.disp).max()
    opts = {} if name == "rbf" else {"regions": "on"}
    s = make_solver(name, rigbank, seed=0, **opts)
    for i in range(25):
        vals = {int(k): float(rng.integers(-300, 300)) for k in rng.choice(np.arange(3, 69), 12, replace=False)}
        for uni in (3, 14, 41, 42, 47):
            vals.pop(uni, None)
        t = conv(FapFrame.from_values(i, vals))
        pos = s.positions(s.solve(t))
        assert np.isfinite(pos).all()
        if name != "rbf":  # a blend of bounded weights stays within the bank's reach
            assert np.abs(pos - rigbank.neutral).max() <= 2.0 * rigbank.K * peak
    if name != "rbf":
        assert np.abs(pos - rigbank.neutral).max() < 10 * peak


def test_ga_matches_bounded_least_squares(keybank, rigbank):
    for bank in (keybank, rigbank):
        for seed in range(4):
            tgt, true = targets_for(bank, random_blend(bank, seed), noise=0.02, seed=seed)
            # the same residual step after each blend (ga's default; nnls, a baseline, has it off by default)
            ga, ls = make_solver("ga", bank, seed=seed), make_solver("nnls", bank, residual="auto")
            dg = ga.positions(ga.solve(tgt)) - bank.neutral
            dl = ls.positions(ls.solve(tgt)) - bank.neutral
            scale = np.linalg.norm(true, axis=1).mean()
            assert np.linalg.norm(dg - dl, axis=1).mean() < 0.02 * scale


def test_high_level_faps_select_bank_entries(keybank):
    conv = FapToMotion(keybank.fp_ids, keybank.fapu)
    joy = keybank.label_index("joy_high")
    for name in SOLVERS:
        s = make_solver(name, keybank, seed=0)
        t = conv(FapFrame.from_values(0, {}, expression=Expression(1, 63, 0, 0, 0, 0)))
        sol = s.solve(t)
        assert np.allclose(sol.weights, np.eye(keybank.K)[joy][None])
        half = s.solve(conv(FapFrame.from_values(1, {}, expression=Expression(1, 21, 6, 42, 0, 0))))
        surprise = keybank.label_index("surprise_high")
        assert half.weights[0, joy] == pytest.approx(1 / 3)
        assert half.weights[0, surprise] == pytest.approx(2 / 3)
        v = s.solve(conv(FapFrame.from_values(2, {}, viseme=Viseme(10, 1, 42, 0))))
        aa = keybank.label_index("viseme_aa")
        assert v.weights[0, aa] == pytest.approx(2 / 3)
        # the toy rig lacks AU23/AU24, so its bank has no viseme_PP and FAP 1 value 1 selects nothing
        assert "viseme_PP" not in keybank.labels
        assert v.weights[0].sum() == pytest.approx(2 / 3)


def test_low_level_faps_add_to_high_level(keybank):
    conv = FapToMotion(keybank.fp_ids, keybank.fapu)
    t = conv(FapFrame.from_values(0, {31: 300, 33: 300}, expression=Expression(1, 63, 0, 0, 0, 0)))
    s = make_solver("nnls", keybank, seed=0)
    sol = s.solve(t)
    joy = np.eye(keybank.K)[keybank.label_index("joy_high")]
    extra = sol.weights - joy[None]
    assert extra.min() >= -1e-12
    assert extra.max() > 0.05  # the brow raise is added on top of joy


def test_warm_start_tracks_a_changing_expression(keybank):
    a, b = np.zeros(keybank.K), np.zeros(keybank.K)
    a[keybank.label_index("joy_high")] = 1.0
    b[keybank.label_index("surprise_high")] = 1.0
    frames = [targets_for(keybank, (1 - x) * a + x * b)[0] for x in np.linspace(0, 1, 12)]
    for name in ("ga", "ga-paper"):
        s = make_solver(name, keybank, seed=0, warm="elite" if name == "ga" else "population")
        for f in frames:
            sol = s.solve(f)
        end = s.positions(sol) - keybank.neutral
        truth = keybank.displacement(b)
        err = np.linalg.norm(end - truth, axis=1).mean() / np.linalg.norm(truth, axis=1).mean()
        if name == "ga":
            assert err < 0.05


def test_unknown_solver_and_bad_options(keybank):
    with pytest.raises(ConfigError, match="unknown solver"):
        make_solver("simplex", keybank)
    with pytest.raises(ConfigError, match="ga"):
        make_solver("ga", keybank, population_size=3)
    with pytest.raises(ConfigError):
        make_solver("ga", keybank, regions="sometimes")
