"""FAP frames to feature-point motion: sign and axis of every low-level FAP, rotations, masked policies."""

import numpy as np
import pytest

from fapstream.mpeg4 import FAPS, FapFrame, FapToMotion, Fapu, Viseme
from fapstream.mpeg4.faps import LINEAR
from fapstream.mpeg4.fdp import FP_IDS

FAPU = Fapu(ES0=6.4, IRISD0=1.1, ENS0=3.6, MNS0=1.9, MW0=5.0)
# what each motion word means in MPEG-4 axes, written independently of the table's vectors
EXPECTED_AXIS = {"left": (0, +1), "right": (0, -1), "up": (1, +1), "down": (1, -1), "forward": (2, +1)}


@pytest.mark.parametrize("f", [f for f in FAPS if f.kind == LINEAR], ids=lambda f: f.name)
def test_every_linear_fap_moves_its_point_along_its_axis(f):
    conv = FapToMotion(FP_IDS, FAPU)
    t = conv(FapFrame.from_values(0, {f.number: 512}))
    p = FP_IDS.index(f.fp)
    axis, sign = EXPECTED_AXIS[f.motion]
    expected = np.zeros(3)
    expected[axis] = sign * 512 * getattr(FAPU, f.unit + "0") / 1024
    assert np.allclose(t.disp[p], expected)
    assert t.mask[p, axis]
    others = np.ones_like(t.disp, bool)
    others[p] = False
    assert not t.disp[others].any()


def test_fp_components_are_unique_per_fap():
    conv = FapToMotion(FP_IDS, FAPU)
    keys = [(p, a) for _, p, a, _ in conv.components]
    assert len(keys) == len(set(keys))


def test_rotations_in_radians():
    conv = FapToMotion(FP_IDS, FAPU)
    t = conv(FapFrame.from_values(0, {48: 10000, 49: -50000, 50: 100000, 23: 2000, 24: 3000, 25: -4000, 26: 5000}))
    assert np.allclose(t.head, [0.1, -0.5, 1.0])
    assert np.allclose(t.eyes, [[0.02, -0.04], [0.03, 0.05]])
    assert not t.disp.any()


def test_pupil_and_tongue_roll():
    conv = FapToMotion(FP_IDS, FAPU)
    t = conv(FapFrame.from_values(0, {29: 1024, 30: -512, 47: 30000}))
    assert np.allclose(t.pupil, [1.1, -0.55])
    assert t.tongue_roll == pytest.approx(0.3)


def test_faps_on_points_the_face_lacks_are_reported():
    conv = FapToMotion(["2.1", "9.3"], FAPU)
    assert 31 in conv.unsupported
    assert 3 not in conv.unsupported
    t = conv(FapFrame.from_values(0, {3: 100, 31: 200}))
    assert t.disp.shape == (2, 3)
    assert t.disp[0, 1] < 0


def _seq():
    return [
        FapFrame.from_values(0, {3: 100, 31: 50}),
        FapFrame.from_values(1, {31: 60}),  # open_jaw masked off
        FapFrame.from_values(2, {3: 300}),
    ]


def test_masked_zero_policy():
    conv = FapToMotion(["2.1", "4.1"], FAPU, masked="zero")
    out = [conv(f) for f in _seq()]
    assert out[1].disp[0, 1] == 0
    assert out[1].mask[0, 1]
    assert out[2].disp[1, 1] == 0
    assert out[2].mask[1, 1]


def test_masked_hold_policy():
    conv = FapToMotion(["2.1", "4.1"], FAPU, masked="hold")
    out = [conv(f) for f in _seq()]
    assert out[1].disp[0, 1] == pytest.approx(-100 * FAPU.MNS0 / 1024)
    assert out[1].mask[0, 1]
    assert out[2].disp[1, 1] == pytest.approx(60 * FAPU.ENS0 / 1024)
    conv.reset()
    assert conv(_seq()[1]).disp[0, 1] == 0


def test_masked_free_policy():
    conv = FapToMotion(["2.1", "4.1"], FAPU, masked="free")
    out = [conv(f) for f in _seq()]
    assert not out[1].mask[0, 1]
    assert out[1].disp[0, 1] == 0
    assert out[1].mask[1, 1]


def test_faps_the_stream_never_uses_are_free_under_every_policy():
    for policy in ("zero", "hold", "free"):
        conv = FapToMotion(["2.1", "4.1", "9.3"], FAPU, masked=policy, used={3, 31})
        t = conv(FapFrame.from_values(0, {3: 10}))
        assert t.mask[0, 1]
        assert not t.mask[2].any()  # raise_nose / bend_nose are never sent
        assert t.mask[1, 1] == (policy != "free")


def test_components_no_fap_names_are_never_constrained():
    conv = FapToMotion(FP_IDS, FAPU)
    t = conv(FapFrame.from_values(0, {}))
    p = FP_IDS.index("2.2")
    assert list(t.mask[p]) == [False, True, True]  # FAP 4 (y) and FAP 17 (z); nothing moves it in x
    assert t.is_neutral


def test_high_level_records_pass_through_and_hold():
    conv = FapToMotion(FP_IDS, FAPU, masked="hold")
    a = conv(FapFrame.from_values(0, {}, viseme=Viseme(1, 0, 63, 0)))
    b = conv(FapFrame.from_values(1, {}))
    assert a.viseme == b.viseme == Viseme(1, 0, 63, 0)
    assert not a.is_neutral
    z = FapToMotion(FP_IDS, FAPU, masked="zero")
    z(FapFrame.from_values(0, {}, viseme=Viseme(1, 0, 63, 0)))
    assert z(FapFrame.from_values(1, {})).viseme is None


def test_bad_policy():
    with pytest.raises(ValueError, match="zero, hold, free"):
        FapToMotion(FP_IDS, FAPU, masked="keep")
