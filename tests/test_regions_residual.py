"""Region layouts (4, 8, learned) and the residual step: weights sum to 1, determinism, the layout travels with
the weights, exact neutral on an all-zero frame, no explosion on a localised bank, never worse than the blend on
a rig bank, better than it on a key-expression bank, and the solved records rebuild the solver's meshes."""

from pathlib import Path

import numpy as np
import pytest
from toyface import toy_rig

from fapstream.bank.bank import build_bank
from fapstream.bank.layouts import kmeans, layout_data, layout_names, soft_cells
from fapstream.errors import ConfigError
from fapstream.mpeg4 import FapFrame, FapToMotion
from fapstream.solvers import evaluate as ev
from fapstream.solvers.base import make_solver

LAYOUTS = ("4", "6", "8", "learned")


def fap_targets(bank, disp, number=0):
    """The targets a FAP stream carries for a true displacement (V, 3)."""
    from fapstream.bank.encode import FapEncoder

    return ev.fap_targets(bank, FapToMotion(bank.fp_ids, bank.fapu), FapEncoder(bank, rotations=False), number, disp)


@pytest.mark.parametrize("name", LAYOUTS)
def test_layout_weights_sum_to_one_and_are_deterministic(toyrig, keybank, name):
    data = layout_data(keybank, name)
    W = data.weights
    assert W.shape == (keybank.V, len(data.names))
    assert W.dtype == np.float32
    assert data.R >= 4
    assert np.isfinite(W).all()
    assert W.min() >= 0.0
    assert np.allclose(W.sum(axis=1), 1.0, atol=1e-6)
    assert data.fit.shape == (keybank.P, data.R)
    assert np.allclose(data.fit.sum(axis=1), 1.0, atol=1e-9)
    assert len(set(data.names)) == data.R
    again = layout_data(build_bank(toyrig, "default"), name)  # a fresh bank: nothing cached
    assert again.names == data.names
    assert np.array_equal(again.weights, W)
    assert np.array_equal(again.fit, data.fit)
    assert (W.max(axis=0) > 0.5).all()  # every region owns some vertices


def test_layouts_are_anatomical_where_they_say(keybank):
    v = keybank.with_layout("8")
    fp = dict(zip(v.fp_ids, v.regions[v.fp_vertex], strict=True))
    top = {name: v.region_names[int(np.argmax(fp[pid]))] for name, pid in
           (("left brow", "4.3"), ("right brow", "4.4"), ("left eye", "3.1"), ("nose", "9.3"),
            ("left mouth corner", "8.3"), ("right mouth corner", "8.4"), ("chin", "2.1"), ("upper lip", "8.1"),
            ("lower lip", "8.2"))}
    assert top == {"left brow": "brow_left", "right brow": "brow_right", "left eye": "eye_left", "nose": "nose",
                   "left mouth corner": "mouth_left", "right mouth corner": "mouth_right", "chin": "jaw",
                   "upper lip": "nose", "lower lip": "jaw"}
    assert np.allclose(v.regions[v.fp_vertex[v.fp_index("8.1")], [v.region_names.index("nose")]], 1.0)


def test_layout_6_keeps_the_brows_apart(keybank):
    v = keybank.with_layout("6")
    top = {p: v.region_names[int(np.argmax(v.regions[v.fp_vertex[v.fp_index(p)]]))]
           for p in ("4.1", "4.2", "4.5", "4.6", "3.1", "3.2", "8.3", "8.4")}
    assert top == {"4.1": "brow_left", "4.2": "brow_right", "4.5": "brow_left", "4.6": "brow_right",
                   "3.1": "upper_left", "3.2": "upper_right", "8.3": "lower_left", "8.4": "lower_right"}
    q = keybank.regions.astype(np.float64)  # the quadrants: 6 only splits the upper two
    assert np.allclose(v.regions[:, [0, 2]].sum(axis=1), q[:, 0], atol=1e-5)
    assert np.allclose(v.regions[:, 4:], q[:, 2:], atol=1e-5)


def test_soft_cells_blend_over_the_seam_and_kmeans_is_seeded():
    d = np.array([[0.0, 5.0], [1.0, 1.2], [3.0, 2.0], [np.inf, 0.0]])
    w = soft_cells(d, 1.0)
    assert np.allclose(w.sum(axis=1), 1)
    assert np.allclose(w[0], [1, 0])
    assert np.allclose(w[3], [0, 1])
    assert 0.5 < w[1, 0] < 1.0
    assert 0 < w[1, 1] < 0.5  # within the seam: both, the nearer more
    x = np.random.default_rng(1).normal(size=(300, 4)) + np.repeat(np.eye(4) * 6, 75, axis=0)
    a, b = kmeans(x, 4, seed=0), kmeans(x, 4, seed=0)
    assert np.array_equal(a, b)
    assert len(np.unique(a)) == 4


def test_with_layout_views_share_the_bank_and_blends_check_their_layout(keybank):
    v8 = keybank.with_layout("8")
    assert v8.layout == "8"
    assert v8.disp is keybank.disp
    assert keybank.with_layout("8") is v8
    assert v8.with_layout("4") is keybank
    assert keybank.layout == "4"
    assert np.array_equal(keybank.with_layout("4").regions, keybank.regions)
    w8 = np.zeros((8, keybank.K))
    w8[:, 0] = 1.0
    assert np.allclose(v8.displacement(w8), keybank.displacement(w8[0]), atol=1e-5)  # rows sum to 1
    with pytest.raises(ValueError, match="regions of layout 4"):
        keybank.displacement(w8)
    with pytest.raises(ConfigError, match="expected one of 4, 6, 8, learned"):
        layout_data(keybank, "16")


@pytest.mark.parametrize("regions, R", [("4", 4), (4, 4), ("on", 4), ("auto", 6), ("6", 6), (6, 6), ("8", 8), (8, 8),
                                        ("learned", 8), ("off", 1)])
def test_regions_option_picks_a_layout(keybank, regions, R):
    s = make_solver("ga", keybank, regions=regions)
    assert s.R == R
    assert s.bank.regions.shape[1] == (R if R > 1 else 4)
    assert s.layout == ("4" if regions in ("on", 4, "off") else "6" if regions == "auto" else str(regions))


def test_regions_and_residual_options_are_checked(keybank, rigbank):
    with pytest.raises(ConfigError, match="regions: expected one of auto, on, off, 4, 6, 8, learned, got '12'"):
        make_solver("ga", keybank, regions="12")
    with pytest.raises(ConfigError, match="residual: expected one of auto, off, bank, full, got 'on'"):
        make_solver("ga", keybank, residual="on")
    # YAML, in a config or a --solver-option value, reads off as false
    assert make_solver("ga", keybank, residual=False).residual_step is None
    assert make_solver("ga", keybank, regions=False).regions is False
    assert make_solver("ga", keybank).residual_step.mode == "full"  # auto: on for key expressions
    assert make_solver("ga", rigbank).residual_step is None  # auto: off for a rig's own units
    assert make_solver("ga-paper", keybank).residual_step is None
    assert make_solver("nnls", keybank).residual_step is None
    assert make_solver("ga", keybank, residual="bank").adds_field is False


@pytest.mark.parametrize("regions", LAYOUTS + ("off",))
def test_all_zero_frame_is_exactly_neutral(keybank, regions):
    s = make_solver("ga", keybank, regions=regions, residual="full")
    conv = FapToMotion(keybank.fp_ids, keybank.fapu)
    s.solve(fap_targets(keybank, keybank.displacement(np.eye(keybank.K)[3])))  # a moving frame first
    sol = s.solve(conv(FapFrame.from_values(1, {})))
    assert not sol.weights.any()
    assert sol.coef is None
    assert np.array_equal(s.positions(sol), keybank.neutral)


@pytest.mark.parametrize("regions", LAYOUTS)
def test_residual_is_deterministic(keybank, regions):
    truth = ev.truth_sequence(build_bank(toy_rig(), "rig"), keybank, frames=14, seed=3)
    frames = [fap_targets(keybank, d, i) for i, d in enumerate(truth)]
    runs = []
    for _ in range(2):
        s = make_solver("ga", keybank, seed=5, regions=regions, residual="full")
        runs.append([s.solve(f) for f in frames])
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a.weights, b.weights)
        assert (a.coef is None and b.coef is None) or np.array_equal(a.coef, b.coef)


@pytest.mark.parametrize("regions", ("on", "8", "learned", "off"))
def test_no_explosion_on_a_localised_rig_bank(rigbank, regions):
    rng = np.random.default_rng(0)
    conv = FapToMotion(rigbank.fp_ids, rigbank.fapu)
    peak = np.abs(rigbank.disp).max()
    s = make_solver("ga", rigbank, seed=0, regions=regions, residual="full")
    for i in range(25):
        vals = {int(k): float(rng.integers(-300, 300)) for k in rng.choice(np.arange(3, 69), 12, replace=False)}
        for uni in (3, 14, 41, 42, 47):
            vals.pop(uni, None)
        t = conv(FapFrame.from_values(i, vals))
        sol = s.solve(t)
        pos = s.positions(sol)
        assert np.isfinite(pos).all()
        assert np.isfinite(sol.weights).all()
        asked = np.abs(t.disp[t.mask]).max() if t.mask.any() else 0.0
        assert np.abs(pos - rigbank.neutral).max() <= 4.0 * rigbank.K * peak + 10.0 * asked


def _seq_error(bank, truth, **opts):
    rows = ev.sequence_eval(bank, truth, [("m", "ga", opts)], floors=False)
    return rows[0].rel, rows[0].fp


@pytest.mark.slow
def test_residual_never_worse_on_a_rig_bank_and_better_on_key_expressions(rigbank, keybank):
    for make in (ev.truth_sequence, ev.asymmetric_sequence, ev.new_expression_sequence):
        truth = make(rigbank, keybank, 120, 0)
        blend, _ = _seq_error(rigbank, truth, residual="off")
        assert _seq_error(rigbank, truth)[0] == blend  # auto: off on a rig bank, bit for bit
        for mode in ("bank", "full"):
            # forced on, it stays within 1 % (exactly equal on both real faces: rounding explains what is left)
            err, _ = _seq_error(rigbank, truth, residual=mode)
            assert err <= 1.01 * blend + 1e-9, (make.__name__, mode, err, blend)
        key_blend, key_fp = _seq_error(keybank, truth, residual="off")
        key_res, res_fp = _seq_error(keybank, truth, residual="full")
        assert key_res < key_blend, (make.__name__, key_res, key_blend)
        assert res_fp < key_fp, (make.__name__, key_res, key_blend)


def test_field_moves_only_what_the_bank_moves(keybank):
    s = make_solver("ga", keybank, residual="full")
    step = s.residual_step
    assert not s.field(np.zeros((keybank.P, 3))).any()
    coef = np.zeros((keybank.P, 3))
    coef[keybank.fp_index("8.3"), 1] = 1.0
    f = s.field(coef)
    still = np.setdiff1d(np.arange(keybank.V), step.field_vertices())
    assert not f[still].any()
    assert np.abs(f).max() <= 1.0 + 1e-6
    assert f[:, [0, 2]].max() == 0
    near = keybank.fp_vertex[keybank.fp_index("8.3")]
    assert near in step.field_vertices()
    assert f[near, 1] == pytest.approx(1.0, abs=1e-5)  # the kernel is 1 at its FP


@pytest.mark.parametrize("regions", ("auto", "8"))
def test_solved_records_rebuild_the_solvers_meshes(tmp_path, keybank, regions):
    from fapstream.pipeline.frames import SolvedFrames, new_stream, solve_into

    path = tmp_path / "bank.npz"
    keybank.save(path)
    rb = build_bank(toy_rig(), "rig")
    truth = ev.asymmetric_sequence(rb, keybank, 8, 1)
    from fapstream.bank.encode import FapEncoder

    enc = FapEncoder(keybank, rotations=False)
    frames = [enc.frame(i, keybank.neutral + d) for i, d in enumerate(truth)]
    s = make_solver("ga", keybank, regions=regions)
    stream = solve_into(new_stream(keybank, str(path), s, len(frames), str(tmp_path / "rec.bin")), keybank, s, frames)
    assert stream.with_coef
    assert stream.layout == s.layout
    assert stream.R == s.R
    src = SolvedFrames(stream)  # loads the bank file, as a render process does
    s.reset()
    conv = FapToMotion(keybank.fp_ids, keybank.fapu)
    for i, fr in enumerate(frames):
        want = s.positions(s.solve(conv(fr)))
        assert np.allclose(src.positions(i), want, atol=2e-4), i


def test_regions_picture(keybank, tmp_path):
    from fapstream.bank.preview import regions_picture

    out = tmp_path / "regions.png"
    img = regions_picture(keybank, str(out), cell=(120, 150), label_height=40)
    assert img.shape == (190, 4 * 120, 3)
    assert out.is_file()
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # colours, seams, shading
    assert layout_names() == list(LAYOUTS)


def test_evaluation_sequences_and_floors(rigbank, keybank):
    for make in (ev.asymmetric_sequence, ev.new_expression_sequence):
        a, b = make(rigbank, keybank, 30, 2), make(rigbank, keybank, 30, 2)
        assert a.shape == (30, rigbank.V, 3)
        assert np.array_equal(a, b)
        assert np.abs(a).max() > 0.1
        assert not a[0].any()  # every sequence starts from the neutral face
    truth = ev.new_expression_sequence(rigbank, keybank, 24, 0)
    rows = {r.name: r for r in ev.sequence_eval(keybank, truth, [v for v in ev.VARIANTS if v[0] == "ga"])}
    for name in ("oracle, 4 regions", "oracle, 8 regions", "oracle, learned regions", "oracle, 4 regions, signed"):
        assert name in rows
        assert np.isfinite(rows[name].rel)
    assert rows["oracle, 4 regions, signed"].rel <= rows["oracle, 4 regions"].rel + 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("sample", ["smile", "speech", "surprise", "blink_turn"])
def test_residual_stays_plausible_on_partial_sample_streams(sample):
    """Real streams, most of them sending only some FAPs: with the residual step no vertex moves more than 1.5x
    the larger of the blend's own largest motion and the largest FP motion the frame asks for, plus 1 % of ES0
    (ten FAP units: below what the stream resolves). Measured on the built-in head: at most 1.15x on frames that
    move more than 2 % of ES0."""
    from fapstream.bank.sources import load_bank
    from fapstream.mpeg4.fapfile import open_fap

    bank = load_bank("default")
    conv = FapToMotion(bank.fp_ids, bank.fapu)
    blend, full = make_solver("ga", bank, residual="off"), make_solver("ga", bank)
    assert full.residual_step is not None
    with open_fap(Path(__file__).resolve().parent.parent / "samples" / f"{sample}.fap") as reader:
        frames = list(reader)
    for i, fr in enumerate(frames):
        t = conv(fr)
        a, b = blend.solve(t), full.solve(t)
        asked = float(np.abs(t.disp[t.mask]).max()) if t.mask.any() else 0.0
        m0 = np.linalg.norm(blend.positions(a) - bank.neutral, axis=1).max()
        m1 = np.linalg.norm(full.positions(b) - bank.neutral, axis=1).max()
        assert m1 <= 1.5 * max(m0, asked) + 0.01 * bank.fapu.ES0, (sample, i, m1, m0, asked)


def test_field_basis_is_what_an_exporter_would_carry(keybank):
    s = make_solver("ga", keybank)
    coef = np.zeros((keybank.P, 3))
    coef[s.residual_step.sayable] = np.random.default_rng(0).normal(size=int(s.residual_step.sayable.sum()))
    fp, axis = np.nonzero(coef)
    basis = s.residual_step.field_basis(fp, axis)  # (n, V, 3): one morph target per component
    assert np.allclose(np.tensordot(coef[fp, axis], basis, axes=1), s.field(coef), atol=1e-4)


def test_layouts_are_stored_in_the_bank_file(keybank, tmp_path):
    from fapstream.bank.bank import Bank

    path = tmp_path / "bank.npz"
    keybank.save(path)
    loaded = Bank.load(path)
    assert set(loaded.__dict__.get("_layout_data", {})) == {"6", "8", "learned"}  # built with every layout; read back
    for name in ("6", "8", "learned"):
        a, b = keybank.layout_data(name), loaded.layout_data(name)
        assert a.names == b.names
        assert np.array_equal(a.weights, b.weights)
        assert np.allclose(a.fit, b.fit)
    assert loaded.layout == "4"
    assert np.array_equal(loaded.regions, keybank.regions)


def test_weight_only_players_keep_the_residual_in_the_banks_span(keybank):
    s = make_solver("ga", keybank, fields=False)
    assert s.residual_step.mode == "bank"
    assert not s.adds_field
    with pytest.raises(ConfigError, match="residual=full adds a smooth field"):
        make_solver("ga", keybank, fields=False, residual="full")


def test_residual_and_regions_off_from_the_command_line(tmp_path):
    from fapstream.cli import main

    out = tmp_path / "f_%04d.png"
    fap = Path(__file__).resolve().parent.parent / "samples" / "smile.fap"
    assert main([str(fap), "-o", str(out), "--frames", "5:6", "--size", "64x64",
                 "--solver-option", "residual=off", "--solver-option", "regions=off"]) == 0
    assert (tmp_path / "f_0000.png").is_file()


def test_bank_preview_regions_cli(tmp_path, capsys):
    from fapstream.cli import main

    out = tmp_path / "r.png"
    assert main(["bank", "preview", "default", "-o", str(out), "--regions", "4,learned"]) == 0
    from PIL import Image

    assert Image.open(out).size == (2 * 300, 380 + 64)
    assert main(["bank", "preview", "default", "-o", str(tmp_path / "x.png"), "--regions", "5"]) == 2
    assert "--regions 5: expected all or a comma list of 4, 6, 8, learned" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_gltf_output_plays_the_bank_span_step_and_refuses_the_field(tmp_path):
    from fapstream.pipeline.play import PlayOptions, play
    from fapstream.pipeline.prepare import prepare

    fap = Path(__file__).resolve().parent.parent / "samples" / "smile.fap"
    with pytest.raises(ConfigError, match=r"x\.glb: residual=full adds a smooth field"):
        play(fap, str(tmp_path / "x.glb"), PlayOptions(solver_options={"residual": "full"}))
    assert not (tmp_path / "x.glb").exists()
    assert prepare(fap, PlayOptions(), output=str(tmp_path / "y.glb")).solver.residual_step.mode == "bank"
    assert prepare(fap, PlayOptions(), output=str(tmp_path / "y.mp4")).solver.residual_step.mode == "full"


def test_auto_falls_back_to_the_quadrants_on_a_face_without_brow_points(keybank):
    import dataclasses

    keep = np.array([not p.startswith("4.") for p in keybank.fp_ids])
    browless = dataclasses.replace(keybank, fp_ids=tuple(np.asarray(keybank.fp_ids)[keep]),
                                   fp_vertex=keybank.fp_vertex[keep])
    browless.__dict__.pop("_layout_data", None)
    browless.__dict__.pop("_layout_views", None)
    with pytest.raises(ConfigError, match="layout 6 needs brow"):
        browless.layout_data("6")
    s = make_solver("ga", browless)
    assert s.layout == "4"
    assert s.R == 4


def test_a_bank_file_with_bad_stored_layout_weights_is_refused(keybank, tmp_path):
    from fapstream.bank.bank import Bank
    from fapstream.errors import BankError

    path = tmp_path / "bank.npz"
    keybank.save(path)
    with np.load(path) as z:
        members = {k: z[k] for k in z.files}
    members["layout_6_weights"] = members["layout_6_weights"] * 2.0
    bad = tmp_path / "bad.npz"
    np.savez(bad, **members)
    with pytest.raises(BankError, match=r"bad\.npz: member 'layout_6_weights': region weights must be non-negative"):
        Bank.load(bad)


@pytest.mark.slow
def test_seed_check_reports_the_default_against_the_old_one_per_seed(tmp_path, capsys):
    import json

    from fapstream.cli import main

    out = tmp_path / "seeds.json"
    assert main(["eval", "--seed-check", "0,3", "--frames", "16", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["seeds"] == [0, 3]
    assert set(data["rigs"]["fapstream-head"]) == set(ev.SEQUENCES)
    for name, entry in data["rigs"]["fapstream-head"].items():
        ratios = [x["ratio"] for x in entry["per_seed"]]
        assert [x["seed"] for x in entry["per_seed"]] == [0, 3]
        assert all(abs(x["ratio"] - x["ga"] / x["old"]) < 1e-12 and x["jitter"] > 0 for x in entry["per_seed"])
        assert entry["mean_ratio"] == pytest.approx(np.mean(ratios))
        assert entry["worst_ratio"] == max(ratios)
        assert f"fapstream-head {name:<16}" in text
    # the two seeds draw different sequences
    seq = data["rigs"]["fapstream-head"]["sequence"]["per_seed"]
    assert seq[0]["old"] != seq[1]["old"]
    assert main(["eval", "--seed-check", "1,-2"]) == 2
    assert "--seed-check: expected comma-separated non-negative integers, got 1,-2" in capsys.readouterr().err
