"""The solver evaluation runs and ranks the methods as measured on real faces (on the toy rig)."""

import numpy as np
import pytest
from toyface import toy_rig

from fapstream.bank.bank import build_bank
from fapstream.solvers import evaluate as ev


@pytest.fixture(scope="module")
def banks():
    rig = toy_rig()
    return build_bank(rig, "rig"), build_bank(rig, "default")


@pytest.mark.slow
def test_sequence_evaluation_ranks_methods(banks):
    rig_bank, key_bank = banks
    truth = ev.truth_sequence(rig_bank, key_bank, frames=30, seed=1)
    assert truth.shape == (30, rig_bank.V, 3)
    assert np.abs(truth).max() > 0.1
    rows = {r.name: r for r in ev.sequence_eval(rig_bank, truth)}
    assert rows["oracle (best blend)"].rel < 1e-4  # the truth is made of the rig bank's own entries
    assert rows["nnls"].rel < 0.05
    assert rows["ga"].rel < rows["nnls"].rel * 1.1 + 1e-3
    assert rows["rbf"].rel > rows["ga"].rel
    assert rows["ga-paper"].rel > rows["ga"].rel
    assert rows["ga-paper"].extra["jitter"] > rows["ga"].extra["jitter"]
    key = {r.name: r for r in ev.sequence_eval(key_bank, truth)}
    assert key["oracle, 4 regions"].rel <= key["oracle (best blend)"].rel + 1e-9


def test_leave_one_out_and_table(banks):
    _, key_bank = banks
    small = ev.subset(key_bank, list(range(8)))
    rows = ev.leave_one_out(small, variants=[v for v in ev.VARIANTS if v[1] in ("ga", "nnls")])
    text = ev.format_table(rows, "LOO")
    assert "ga" in text
    assert "oracle" in text
    assert all(np.isfinite(r.rel) for r in rows)


def test_fitness_plot(banks, tmp_path):
    _, key_bank = banks
    truth = ev.truth_sequence(banks[0], key_bank, frames=13, seed=2)
    from fapstream.bank.encode import FapEncoder
    from fapstream.mpeg4.motion import FapToMotion

    t = ev.fap_targets(key_bank, FapToMotion(key_bank.fp_ids, key_bank.fapu), FapEncoder(key_bank, rotations=False),
                       0, truth[12])
    hist = ev.fitness_history(key_bank, t)
    h = np.asarray(hist["ga-paper"])
    assert h.shape == (4, 71)
    assert np.all(np.diff(h, axis=1) >= 0)  # the best-ever fitness never drops
    out = tmp_path / "fit.png"
    ev.plot_history(hist, str(out))
    from PIL import Image

    assert Image.open(out).size == (640, 400)


@pytest.mark.slow
def test_eval_on_a_users_ground_truth_file(tmp_path, capsys):
    from fapstream.bank.sources import load_bank
    from fapstream.cli import main

    bank = load_bank("default")
    rng = np.random.default_rng(0)
    w = np.zeros((6, bank.K))
    w[:, bank.label_index("joy_high")] = np.linspace(0, 1, 6)
    w[:, bank.label_index("brow_up_left")] = rng.uniform(0, 0.5, 6)
    positions = np.stack([bank.positions(x) for x in w]).astype(np.float32)
    npz = tmp_path / "truth.npz"
    np.savez(npz, positions=positions)
    out = tmp_path / "e.json"
    assert main(["eval", "--truth", str(npz), "--json", str(out), "-q"]) == 0
    import json

    rows = {r["name"]: r for r in json.loads(out.read_text())["sequence"]}
    assert rows["ga"]["rel"] < 0.05
    assert rows["rbf"]["rel"] > rows["ga"]["rel"]
    assert "warm start" in capsys.readouterr().out
    bad = tmp_path / "bad.npz"
    np.savez(bad, positions=positions[:, :10])
    assert main(["eval", "--truth", str(bad), "-q"]) == 2


@pytest.mark.slow
def test_the_default_beats_the_old_default_on_the_built_in_head():
    # the head has contact rules (lips, lids) the toy face lacks: a rule that holds the residual step too hard
    # once made the default four times worse than the old default here while every other test passed
    _, rig_bank, key_bank = ev.rig_banks("default")
    pair = [v for v in ev.VARIANTS if v[0] in ("ga", ev.OLD_DEFAULT)]
    for name, make in ev.SEQUENCES.items():
        rows = {r.name: r for r in ev.sequence_eval(key_bank, make(rig_bank, key_bank, 120, 0), pair, seed=0,
                                                    floors=False)}
        assert rows["ga"].rel < 0.75 * rows[ev.OLD_DEFAULT].rel, (name, rows["ga"].rel, rows[ev.OLD_DEFAULT].rel)
        assert rows["ga"].extra["jitter"] < 1.5, (name, rows["ga"].extra["jitter"])
