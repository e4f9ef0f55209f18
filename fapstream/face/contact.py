"""Contact rules a frame's FP targets must obey on a face whose parts touch, whatever the stream asks.

A stream made on another face (an exaggerated bilabial press, a blink that closes the upper lid by the whole
iris diameter while the lower lid rises too) can ask for the lower of two touching parts to end above the
upper one: the inner lower lip's midpoint (FP 2.3) above the inner upper lip's (FP 2.2), a lower lid's
middle (3.3, 3.4) above its upper lid's (3.1, 3.2). On this face they would pass through each other. They
meet instead: both targets move to touch, halfway between what was asked (:func:`apply_contact`). A blend
can still cross them where its entries move the two FPs in other proportions than the stream (a blink closes
the upper lid by 0.83 of the opening and raises the lower by the rest; a stream that drops the upper lid alone
is best met by more than one blink): the blend is held at contact too (:func:`hold`).

A rig names the rules its face obeys in its metadata (``contact``: ``lips``, ``lids``; the built-in head has
both, ICT-FaceKit none: its inner-lip points cross in its own lip rolls).
"""

from __future__ import annotations

import numpy as np

# rule -> (upper FP, lower FP) pairs, how far apart a deep crossing leaves them (in a FAPU of the face), and
# whether signed corrections of a held blend may close the pair only as far as the blend leaves it open
# ("strict": a lid is a rotation, and corrections that cancel at its middle FP still close it past its corners)
# or until the FPs touch ("net": the lips, whose corrections fit a mouth's opening and closing)
RULES = {
    "lips": ((("2.2", "2.3"),), "MNS0", 0.03, "net"),  # 0.6 mm on the head
    "lids": ((("3.1", "3.3"), ("3.2", "3.4")), "IRISD0", 0.03, "strict"),  # 0.35 mm on the head
}


def meet(upper: int, lower: int, fp_neutral: np.ndarray, disp: np.ndarray, mask: np.ndarray,
         margin: float = 0.0) -> np.ndarray:
    """``disp`` (P, 3) with the vertical targets of FP rows ``upper`` and ``lower`` moved to meet when the lower
    would end above the upper (a copy when changed, else ``disp``): both go to touch, up to ``margin`` (model
    units) apart the deeper the crossing asked (so a blend landing near rather than on them still keeps them
    apart; continuous at contact), about the height halfway between the two asked heights. Targets apart or just
    touching, or one of them unset, are left alone."""
    if not (mask[upper, 1] and mask[lower, 1]):
        return disp
    y_up = fp_neutral[upper, 1] + disp[upper, 1]
    y_lo = fp_neutral[lower, 1] + disp[lower, 1]
    asked = y_up - y_lo
    if asked >= 0.0:
        return disp
    deep = min(-asked / margin, 1.0) if margin > 0 else 0.0
    gap = margin * deep * deep * (3.0 - 2.0 * deep)
    out = disp.copy()
    mid = 0.5 * (y_up + y_lo)
    out[upper, 1] = mid + 0.5 * gap - fp_neutral[upper, 1]
    out[lower, 1] = mid - 0.5 * gap - fp_neutral[lower, 1]
    return out


def contact_pairs(rules, fp_ids, fapu: dict) -> list[tuple[int, int, float, bool]]:
    """(upper row, lower row, margin, strict) of every pair the named ``rules`` hold on a face with these FPs and
    FAPU (margin in model units; strict: see :data:`RULES`); pairs whose FPs the face lacks are left out. An
    unknown rule name raises ValueError."""
    index = {p: i for i, p in enumerate(fp_ids)}
    out = []
    for name in rules:
        if name not in RULES:
            raise ValueError(f"contact rule {name!r}: expected one of {', '.join(RULES)}")
        pairs, unit, share, corrections = RULES[name]
        for up, lo in pairs:
            if up in index and lo in index:
                out.append((index[up], index[lo], share * float(fapu[unit]), corrections == "strict"))
    return out


def apply_contact(pairs, fp_neutral: np.ndarray, disp: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``disp`` with every pair of :func:`contact_pairs` made to meet (see :func:`meet`)."""
    for up, lo, margin, _ in pairs:
        disp = meet(up, lo, fp_neutral, disp, mask, margin)
    return disp


def hold(pairs, fp_neutral: np.ndarray, fp_disp: np.ndarray, member: np.ndarray | None,
         weights: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    """``weights`` (R, K) with the blend held at contact, for every pair of :func:`contact_pairs`: the entries
    that close the pair (positive weight times a closing motion of its FPs, in the regions the two FPs belong
    to) are scaled back until together they close no more than the pair's opening at rest. With ``base`` (a
    blend already held), ``weights`` is ``base`` plus signed corrections (the residual step's), scaled back whole (in
    the pair's regions) until they close no more than ``base`` leaves open: on a strict pair their closing terms
    (of either sign) count, on a net pair their net change, so that the FPs touch (:data:`RULES`). A copy
    when changed, else ``weights``. ``fp_disp`` is the bank's (K, P, 3) FP motion, ``member`` its (P, R) region
    membership of each FP (None: one region)."""
    out = weights
    for up, lo, _, strict in pairs:
        m = np.ones(out.shape[0]) if member is None else 0.5 * (member[up] + member[lo])
        motion = (fp_disp[:, up, 1] - fp_disp[:, lo, 1])[None, :] * m[:, None]  # (R, K) gap change per unit
        gap0 = fp_neutral[up, 1] - fp_neutral[lo, 1]
        if base is None:
            terms, room = out, gap0
            shut = np.where(terms > 0.0, np.minimum(motion * terms, 0.0), 0.0)
            if room + shut.sum() >= 0.0:
                continue
            terms = np.where(shut < 0.0, terms * (room / -shut.sum()), terms)
        else:
            # the corrections may close what the base leaves open: on a strict pair counting only their closing
            # terms, on a net pair their net change. A correction is one combination of entries (often cancelling:
            # one closes, another opens), so it is scaled back whole in the regions the pair belongs to and stays
            # that combination (scaling only its closing entries would leave the others' motion: the skin
            # between the FPs crumpled, the lids opened)
            terms = out - base
            change = motion * terms
            closing = -float((np.minimum(change, 0.0) if strict else change).sum())
            room = max(gap0 + float((motion * base).sum()), 0.0)
            if closing <= room:
                continue
            terms = np.where((m > 0.0)[:, None], terms * (room / closing), terms)
        out = terms if base is None else base + terms
    return out
