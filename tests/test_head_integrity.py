"""The built-in head holds together: brows on the skin, lids outside the eyeballs, lips and teeth apart, no
triangle turned over or exploded — on every bank entry and every frame of every sample (issue 23)."""

from __future__ import annotations

import glob
import os

import numpy as np
import pytest

from fapstream.face.contact import apply_contact, contact_pairs, hold, meet
from fapstream.face.integrity import Integrity

SAMPLES = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "samples", "*.fap")))

# limits in the head's units (cm)
BROW_MM = 0.05  # brows leave the skin by at most 0.5 mm
STRETCH = 3.0  # no edge grows or shrinks by more than 3x (edges under the median count as the median)


@pytest.fixture(scope="module")
def integrity(default_bank):
    return Integrity(default_bank)


def _check(report, where):
    assert report.brow_offset <= BROW_MM, f"{where}: brows {report.brow_offset * 10:.2f} mm off the skin"
    assert report.lid_intrusion <= 0.0, f"{where}: a lid {report.lid_intrusion * 10:.2f} mm inside an eyeball"
    assert report.lip_crossing <= 0.0, f"{where}: FP 2.3 {report.lip_crossing * 10:.2f} mm above FP 2.2"
    assert report.teeth_through <= 0.0, f"{where}: teeth {report.teeth_through * 10:.2f} mm through the lips"
    assert report.stretch <= STRETCH, f"{where}: an edge stretched {report.stretch:.1f}x"
    assert report.triangles_flipped == 0, f"{where}: {report.triangles_flipped} triangles turned over"


# --- the checks find what they are for -------------------------------------------------------------------

def test_neutral_and_a_turned_head_are_clean(integrity, default_bank):
    r = integrity(default_bank.neutral)
    assert r.triangles_flipped == 0
    assert r.stretch == pytest.approx(1.0)
    assert r.brow_offset == pytest.approx(0.0, abs=1e-9)
    th = 0.7
    R = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    turned = integrity(default_bank.neutral @ R.T)
    assert turned.triangles_flipped == 0  # turning as a whole is no fold
    assert turned.brow_offset == pytest.approx(0.0, abs=1e-6)


def test_a_triangle_pushed_across_is_found(integrity, default_bank):
    P = default_bank.neutral.copy()
    t = int(np.flatnonzero(integrity._counted)[5000])
    a, b, _ = default_bank.faces[t]
    P[a] = P[b] + 1.2 * (P[b] - P[a])  # corner a moved across the opposite corner
    assert integrity(P).triangles_flipped >= 1
    assert integrity(P).stretch > 1.5


def test_a_brow_lifted_off_is_found(integrity, default_bank):
    P = default_bank.neutral.copy()
    v = integrity._brow
    f = default_bank.faces[integrity._brow_tris[:, 0]]  # each brow vertex's nearest outline triangle
    n = np.cross(P[f[:, 1]] - P[f[:, 0]], P[f[:, 2]] - P[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    P[v] += 0.1 * n  # 1 mm off the skin
    assert integrity(P).brow_offset == pytest.approx(0.1, rel=0.2)


def test_lid_in_eyeball_lips_crossed_and_teeth_through_are_found(integrity, default_bank):
    b = default_bank
    P = b.neutral.copy()
    c, r, near = integrity._eyes["L"]
    P[near[0]] = c + 0.8 * r * (P[near[0]] - c) / np.linalg.norm(P[near[0]] - c)
    assert integrity(P).lid_intrusion == pytest.approx(0.2 * r, rel=1e-6)
    P = b.neutral.copy()
    P[b.fp_vertex[b.fp_index("2.3")], 1] += 0.1
    assert integrity(P).lip_crossing > 0.05
    P = b.neutral.copy()
    P[integrity._teeth, 2] += 0.5  # the front teeth pushed forward into the lips
    assert integrity(P).teeth_through > 0.0


def test_crossing_targets_meet():
    neutral = np.array([[0.0, 0.01, 0.0], [0.0, 0.0, 0.0]])  # an upper and a lower part, touching at rest
    mask = np.ones((2, 3), bool)
    disp = np.array([[0.0, -0.2, 0.0], [0.0, 0.3, 0.0]])  # the lower would end 0.49 above the upper
    out = meet(0, 1, neutral, disp, mask, margin=0.02)
    y_up, y_lo = neutral[:, 1] + out[:, 1]
    assert y_up - y_lo == pytest.approx(0.02)  # a deep crossing: touching, the whole margin apart
    assert 0.5 * (y_up + y_lo) == pytest.approx(0.5 * (0.01 - 0.2 + 0.3))  # halfway
    press = np.array([[0.0, -0.005, 0.0], [0.0, 0.004, 0.0]])  # pressed to 0.001 apart: allowed
    assert meet(0, 1, neutral, press, mask, margin=0.02) is press
    light = np.array([[0.0, -0.011, 0.0], [0.0, 0.0, 0.0]])  # crossing by 0.001
    y_up, y_lo = neutral[:, 1] + meet(0, 1, neutral, light, mask, margin=0.02)[:, 1]
    assert 0.0 <= y_up - y_lo < 0.001  # barely apart: continuous at contact
    apart = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])
    assert meet(0, 1, neutral, apart, mask) is apart  # an open mouth is left alone
    mask[1, 1] = False
    assert meet(0, 1, neutral, disp, mask) is disp  # the lower one's height is free: nothing to meet


def test_contact_rules_by_name(default_bank):
    fapu = default_bank.fapu.as_dict()
    pairs = contact_pairs(["lips", "lids"], default_bank.fp_ids, fapu)
    names = {(default_bank.fp_ids[u], default_bank.fp_ids[lo]) for u, lo, *_ in pairs}
    assert names == {("2.2", "2.3"), ("3.1", "3.3"), ("3.2", "3.4")}
    assert contact_pairs([], default_bank.fp_ids, fapu) == []
    with pytest.raises(ValueError, match="contact rule 'nose'"):
        contact_pairs(["nose"], default_bank.fp_ids, fapu)
    # a blink that closes the upper lid by the whole iris diameter while the lower lid rises: the lids meet
    b = default_bank
    disp = np.zeros((b.P, 3))
    up, lo = b.fp_index("3.1"), b.fp_index("3.3")
    opening = b.fp_neutral[up, 1] - b.fp_neutral[lo, 1]
    disp[up, 1], disp[lo, 1] = -opening, 0.17
    out = apply_contact(pairs, b.fp_neutral, disp, np.ones((b.P, 3), bool))
    assert (b.fp_neutral[up, 1] + out[up, 1]) - (b.fp_neutral[lo, 1] + out[lo, 1]) >= 0.0


# --- the head ------------------------------------------------------------------------------------------------

def test_a_blend_that_would_cross_the_lids_is_held_at_contact(default_bank):
    b = default_bank
    pairs = contact_pairs(["lids"], b.fp_ids, b.fapu.as_dict())
    up, lo = b.fp_index("3.1"), b.fp_index("3.3")
    w = np.zeros((1, b.K))
    w[0, b.label_index("blink")] = w[0, b.label_index("wink_left")] = 0.62  # the best fit of an upper lid alone

    def gap(weights):
        d = np.einsum("rk,kp->p", weights, b.fp_disp[:, :, 1])
        return (b.fp_neutral[up, 1] + d[up]) - (b.fp_neutral[lo, 1] + d[lo])

    assert gap(w) < -0.2  # crossed by a fifth of the opening
    held = hold(pairs, b.fp_neutral, b.fp_disp, None, w)
    assert gap(held) == pytest.approx(0.0, abs=1e-9)  # touching
    assert held[0, b.label_index("blink")] == pytest.approx(held[0, b.label_index("wink_left")])  # scaled alike
    apart = 0.5 * w
    assert hold(pairs, b.fp_neutral, b.fp_disp, None, apart) is apart  # an open eye is left alone
    # signed corrections on a held blend (the residual step's): those that would close the lid further are
    # scaled back to what the blend leaves open, those that open it stay
    base = np.zeros((1, b.K))
    base[0, b.label_index("blink")] = 0.9
    corr = base.copy()
    corr[0, b.label_index("surprise_high")] -= 0.6  # taking away a lid raise closes the lid
    out = hold(pairs, b.fp_neutral, b.fp_disp, None, corr, base)
    assert gap(corr) < 0.0 <= gap(out) + 1e-9
    assert out[0, b.label_index("blink")] == base[0, b.label_index("blink")]  # the blend itself is kept
    opening = base.copy()
    opening[0, b.label_index("surprise_high")] += 0.3
    assert hold(pairs, b.fp_neutral, b.fp_disp, None, opening, base) is opening


def test_every_bank_entry_holds_together(integrity, default_bank):
    for k, label in enumerate(default_bank.labels):
        _check(integrity(default_bank.positions(np.eye(default_bank.K)[k])), f"entry {label}")


@pytest.mark.slow
def test_every_entry_holds_together_on_its_way(integrity, default_bank):
    # a blend of straight lines between rotations: a lid closing 60-80 % of the way turned a triangle over at
    # the inner canthus while the closed lid did not
    for k, label in enumerate(default_bank.labels):
        for a in (0.25, 0.5, 0.7, 0.85):
            _check(integrity(default_bank.positions(a * np.eye(default_bank.K)[k])), f"entry {label} at {a}")


@pytest.mark.slow
@pytest.mark.parametrize("fap", SAMPLES, ids=[os.path.basename(f) for f in SAMPLES])
def test_every_sample_frame_holds_together(fap, integrity, default_bank):
    from fapstream.api import _unchecked
    from fapstream.bank.posed import frame_positions
    from fapstream.mpeg4.motion import FapToMotion
    from fapstream.pipeline.prepare import prepare

    prep = prepare(fap, _unchecked(bank="default"), render=False)
    solver = prep.solver
    bank = solver.bank
    conv = FapToMotion(bank.fp_ids, bank.fapu, masked=prep.options.masked, used=prep.info.faps_used)
    solver.reset()
    with prep.fap_frames() as frames:
        for i, frame in enumerate(frames):
            sol = solver.solve(conv(frame))
            extra = solver.field(sol.coef) if sol.coef is not None else None
            # no head turn (the checks are of the face's own shape); eye turns included
            P = frame_positions(bank, sol.weights, None, sol.eyes, sol.thrust, extra, np.float64)
            _check(integrity(P), f"{os.path.basename(fap)} frame {i}")


def test_the_head_s_contact_rule_reaches_its_bank_and_the_bank_cache_key(default_bank, toyrig):
    import dataclasses

    from fapstream.bank.sources import rig_fingerprint

    assert {"lips", "lids"} <= set(default_bank.meta["rig_meta"]["contact"])
    ruled = dataclasses.replace(toyrig, meta={**toyrig.meta, "contact": ["lips"]})
    assert rig_fingerprint(ruled) != rig_fingerprint(toyrig)  # a cached bank of the rig before is not reused
    moved = dataclasses.replace(toyrig, meta={**toyrig.meta, "source": "/elsewhere/neutral.obj"})
    assert rig_fingerprint(moved) == rig_fingerprint(toyrig)  # the same files read from elsewhere


def test_the_head_s_triangles_are_mirror_images(default_bank):
    """Mirrored shape targets (AU12_R from AU12_L) deform both sides alike only if the mesh is mirrored too (the
    lips and mouth were not: a mirrored smile folded the right corner only)."""
    from scipy.spatial import cKDTree

    V = default_bank.neutral
    d, mirror = cKDTree(V).query(V * [-1.0, 1.0, 1.0])
    assert d.max() < 1e-6  # every vertex has its mirror image
    names = default_bank.part_names
    faces = default_bank.faces[np.isin(default_bank.face_part, [names.index("lips"), names.index("mouth")])]
    tris = {tuple(sorted(t)) for t in faces.tolist()}  # the lips and the mouth: what the face's targets shape most
    mirrored = {tuple(sorted(mirror[t])) for t in faces.tolist()}
    assert tris == mirrored


def test_a_cancelling_correction_is_held_whole(default_bank):
    # the residual step's corrections are combinations of entries, often cancelling; held at contact, such a
    # combination is scaled back as one, so what is left is still it (not its opening entries alone)
    b = default_bank
    pairs = contact_pairs(["lids"], b.fp_ids, b.fapu.as_dict())
    base = np.zeros((1, b.K))
    base[0, b.label_index("blink")] = 1.0  # closed: nothing left to close
    corr = base.copy()
    corr[0, b.label_index("blink")] += 0.4  # closes further ...
    corr[0, b.label_index("surprise_high")] += 0.5  # ... while another entry opens
    out = hold(pairs, b.fp_neutral, b.fp_disp, None, corr, base)
    d_in, d_out = (corr - base)[0], (out - base)[0]
    assert np.abs(d_out).max() < np.abs(d_in).max()  # scaled back ...
    assert np.allclose(d_out * np.abs(d_in).max(), d_in * np.abs(d_out).max())  # ... as one combination


@pytest.mark.slow
def test_a_blink_with_the_cheeks_and_lips_said_still_keeps_the_brows(integrity, default_bank, tmp_path):
    # a stream that sends the cheeks and lips (a tracked video sends every FAP) closing the eyes fully: the
    # residual step's correction of the lids, held at contact, once crumpled the brows and opened the lids
    from fapstream import FapFrame, write_fap
    from fapstream.api import _unchecked
    from fapstream.bank.posed import frame_positions
    from fapstream.mpeg4.motion import FapToMotion
    from fapstream.pipeline.prepare import prepare

    still = {n: 0.0 for n in (3, 4, 5, 6, 7, 10, 11, 12, 13, 16, 17, 41, 42, *range(51, 61))}
    blink = {19: 1024, 20: 1024, 21: 150, 22: 150, 23: 1163, 24: 1163}
    fap = tmp_path / "blink.fap"
    write_fap(fap, [FapFrame.from_values(0, still), FapFrame.from_values(1, {**still, **blink})], 25.0)
    prep = prepare(fap, _unchecked(bank="default"), render=False)
    solver, bank = prep.solver, prep.solver.bank
    conv = FapToMotion(bank.fp_ids, bank.fapu, masked="zero", used=prep.info.faps_used)
    solver.reset()
    with prep.fap_frames() as frames:
        sols = [solver.solve(conv(f)) for f in frames]
    sol = sols[-1]
    extra = solver.field(sol.coef) if sol.coef is not None else None
    P = frame_positions(bank, sol.weights, None, sol.eyes, sol.thrust, extra, np.float64)
    _check(integrity(P), "blink with cheeks and lips still")
    brows = np.unique(bank.faces[bank.face_part == bank.part_names.index("brows")])
    moved = np.linalg.norm(P[brows] - bank.neutral[brows], axis=1).max()
    assert moved < 0.1, f"the brows moved {moved * 10:.1f} mm in a blink"
    up, lo = bank.fp_index("3.1"), bank.fp_index("3.3")
    assert P[bank.fp_vertex[up], 1] - P[bank.fp_vertex[lo], 1] < 0.1  # and the lids are closed
