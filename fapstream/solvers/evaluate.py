"""Solver evaluation: leave-one-out on a bank, sequences with known ground truth, timing, and the
GA's fitness over generations (the paper's Figure 2b).

Three ground-truth sequences, made of a rig's own action units (so a key-expression bank can only
approximate them): ``sequence`` eases between key expressions at random per-unit intensities with two
random extra units each (:func:`truth_sequence`); ``asymmetric`` mixes one-sided units with two-sided
expressions (:func:`asymmetric_sequence`); ``new expressions`` combines units no key expression uses
together (:func:`new_expression_sequence`). The floors are the best bank blends fitted to the whole true
meshes, per region layout (bounded like the solvers' blends, and signed like the residual step's).

Targets are made the way a FAP stream makes them: each true mesh is FAP-encoded (FP displacement
along each linear FAP's axis, rounded to whole FAPU) and decoded again, so every method sees only
what a .fap file carries. Errors are measured on the bank's skin vertices: the mean and 95th
percentile vertex distance, and the mean distance relative to the mean true displacement
(1.0 = as bad as showing the neutral face).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..bank.bank import Bank
from ..bank.encode import FapEncoder
from ..mpeg4.motion import FapToMotion, FrameTargets
from ..util.text import one_line
from .base import make_solver

MAX_FRAMES = 2000  # a ground-truth sequence: every frame is solved by every method (~ a minute per 100 frames)
MAX_SEEDS = 100  # seed_check: each seed is three sequences solved twice
MAX_SEQUENCE_BYTES = 512 * 2 ** 20  # one sequence of displacements (frames x vertices x 3 float64) in memory

# (row name, solver name, options); "ga" is the default, "ga before" the default before the residual step and
# the brow regions (4 regions, no residual)
OLD_DEFAULT = "ga before: regions=4 residual=off"
VARIANTS = [
    ("ga-paper", "ga-paper", {"regions": "on"}),
    ("ga-paper global", "ga-paper", {"regions": "off"}),
    ("ga", "ga", {}),
    (OLD_DEFAULT, "ga", {"regions": "4", "residual": "off"}),
    ("ga residual=bank (glTF, live)", "ga", {"residual": "bank"}),
    ("ga regions=4", "ga", {"regions": "4"}),
    ("ga residual=off", "ga", {"residual": "off"}),
    ("ga without polish (regions=4)", "ga", {"polish": 0, "regions": "4", "residual": "off"}),
    ("ga regions=8 residual=off", "ga", {"regions": "8", "residual": "off"}),
    ("ga regions=learned res.=off", "ga", {"regions": "learned", "residual": "off"}),
    ("ga regions=8", "ga", {"regions": "8"}),
    ("ga regions=learned", "ga", {"regions": "learned"}),
    ("ga regions=off", "ga", {"regions": "off"}),
    ("nnls", "nnls", {}),
    ("nnls regions=4", "nnls", {"regions": "on"}),
    ("nnls global", "nnls", {"regions": "off"}),
    ("rbf", "rbf", {}),
]
LOO_VARIANTS = [v for v in VARIANTS if v[0] in ("ga-paper", "ga", OLD_DEFAULT, "nnls", "nnls global", "rbf")]
FLOOR_LAYOUTS = ("4", "6", "8", "learned")  # the layouts whose best blends are reported as floors
WARM_VARIANTS = [
    ("ga warm=elite (default)", "ga", {"warm": "elite"}),
    ("ga warm=population", "ga", {"warm": "population"}),
    ("ga cold", "ga", {"warm": "none"}),
    ("ga no polish, warm=elite", "ga", {"warm": "elite", "polish": 0}),
    ("ga no polish, warm=popul.", "ga", {"warm": "population", "polish": 0}),
    ("ga no polish, cold", "ga", {"warm": "none", "polish": 0}),
    ("ga-paper cold", "ga-paper", {"warm": "none"}),
    ("ga-paper warm=population", "ga-paper", {"warm": "population"}),
    ("nnls", "nnls", {}),
    ("nnls smooth=0.05", "nnls", {"smooth": 0.05}),
]


@dataclass
class Row:
    """One line of an evaluation table."""

    name: str
    rel: float  # mean vertex error / mean true displacement
    mean: float  # mean vertex error, model units
    p95: float  # 95th percentile vertex error, model units
    fp: float  # mean FP position error, model units
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """Plain-data form for JSON."""
        return {"name": self.name, "rel": self.rel, "mean": self.mean, "p95": self.p95, "fp": self.fp, **self.extra}


def fap_targets(bank: Bank, conv: FapToMotion, enc: FapEncoder, number: int, disp: np.ndarray) -> FrameTargets:
    """Targets a FAP stream would carry for the true displacement ``disp`` (V, 3)."""
    frame = enc.frame(number, bank.neutral + disp)
    return conv(frame)


def _errors(bank: Bank, got: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Per-frame vertex distances on the skin (F, S), the mean true motion, FP distances (F, P)."""
    skin = bank.skin_vertices if bank.skin_vertices is not None else np.arange(bank.V)
    d = np.linalg.norm(got[:, skin] - true[:, skin], axis=2)
    motion = float(np.linalg.norm(true[:, skin], axis=2).mean())
    fpd = np.linalg.norm(got[:, bank.fp_vertex] - true[:, bank.fp_vertex], axis=2)
    return d, motion, fpd


def _row(name: str, bank: Bank, got: np.ndarray, true: np.ndarray, **extra) -> Row:
    d, motion, fpd = _errors(bank, got, true)
    return Row(name, float(d.mean() / max(motion, 1e-12)), float(d.mean()), float(np.percentile(d, 95)),
               float(fpd.mean()), extra)


def oracle(bank: Bank, true: np.ndarray, regions: bool | str = False, bounded: bool = True) -> np.ndarray:
    """The best bank blend fitted to the whole true meshes (F, V, 3) on the skin: a floor for any bank method.

    ``regions``: False for one blend of the whole face, True for the bank's own layout, or a layout name; per
    region the blend minimises the region-weighted squared vertex error, with weights in [0, 1] (``bounded``,
    like the solvers' blends) or signed (like the residual step's bank-span correction).
    """
    from .jit import kernels

    skin = bank.skin_vertices if bank.skin_vertices is not None else np.arange(bank.V)
    view = bank if regions is True else bank.with_layout(regions) if regions else bank
    rho = view.regions[skin].astype(np.float64) if regions is not False else np.ones((len(skin), 1))
    B = bank.disp[:, skin].reshape(bank.K, -1).T.astype(np.float64)  # (3S, K)
    K, R = bank.K, rho.shape[1]
    Q = np.empty((R, K, K))
    for r in range(R):
        Q[r] = B.T @ (np.repeat(rho[:, r], 3)[:, None] * B)
        Q[r][np.diag_indices(K)] += 1e-12 * max(float(np.trace(Q[r])) / K, 1e-300)  # entries equal in a region
    X = true[:, skin].reshape(len(true), -1)  # (F, 3S)
    out = np.empty_like(true)
    qp = kernels().box_qp
    for i, x in enumerate(X):
        W = np.zeros((R, K))
        for r in range(R):
            c = B.T @ (np.repeat(rho[:, r], 3) * x)
            if bounded:
                qp(np.ascontiguousarray(Q[r]), np.ascontiguousarray(c), W[r], 1.0, 500, 1e-14)
            else:
                W[r] = np.linalg.solve(Q[r], c)
        out[i] = view.displacement(W if R > 1 else W[0])
    return out


def solve_sequence(bank: Bank, targets: list[FrameTargets], solver: str, seed: int = 0,
                   **opts) -> tuple[np.ndarray, float]:
    """Displacements (F, V, 3) a solver gives for a target sequence, and its seconds per frame."""
    s = make_solver(solver, bank, seed=seed, **opts)
    s.prepare()  # one-off tables are start-up, not per-frame cost
    sols = []
    t0 = time.perf_counter()
    for t in targets:
        sols.append(s.solve(t))
    dt = (time.perf_counter() - t0) / max(len(targets), 1)
    return np.stack([s.positions(x) - bank.neutral for x in sols]), dt


def leave_one_out(bank: Bank, variants=LOO_VARIANTS, seed: int = 0) -> list[Row]:
    """Remove each entry, give its FP motion as the target, solve with the rest; rows per variant."""
    truth = bank.disp.astype(np.float64)
    results = {name: [] for name, _, _ in variants}
    results["oracle (best blend)"] = []
    times = {name: [] for name, _, _ in variants}
    for k in range(bank.K):
        sub = subset(bank, [i for i in range(bank.K) if i != k])
        conv = FapToMotion(sub.fp_ids, sub.fapu)
        enc = FapEncoder(sub, rotations=False)
        tg = [fap_targets(sub, conv, enc, 0, truth[k])]
        for name, solver, opts in variants:
            got, dt = solve_sequence(sub, tg, solver, seed=seed, **opts)
            results[name].append(got[0])
            times[name].append(dt)
        results["oracle (best blend)"].append(oracle(sub, truth[k:k + 1], regions=False)[0])
    rows = []
    for name, got in results.items():
        extra = {"s_per_frame": float(np.mean(times[name]))} if name in times else {}
        rows.append(_row(name, bank, np.stack(got), truth, **extra))
    return rows


def subset(bank: Bank, keep: list[int]) -> Bank:
    """A bank with only the given entries (selections re-indexed, dropped entries' weight lost)."""
    import dataclasses

    keep = list(keep)
    return dataclasses.replace(
        bank, labels=tuple(bank.labels[i] for i in keep), disp=bank.disp[keep],
        select={k: v[keep] for k, v in bank.select.items()},
        recipes={bank.labels[i]: bank.recipes.get(bank.labels[i], {}) for i in keep},
    )


def jitter(seq: np.ndarray, vertices: np.ndarray) -> float:
    """Mean second difference of vertex positions over a sequence (F, V, 3): temporal roughness."""
    if len(seq) < 3:
        return 0.0
    d2 = seq[2:, vertices] - 2 * seq[1:-1, vertices] + seq[:-2, vertices]
    return float(np.linalg.norm(d2, axis=2).mean())


def sequence_eval(bank: Bank, truth: np.ndarray, variants=VARIANTS, seed: int = 0, floors: bool = True) -> list[Row]:
    """Accuracy and jitter of each variant on a ground-truth sequence of displacements (F, V, 3);
    ``floors`` adds the best-blend rows (the bank's own limit)."""
    conv = FapToMotion(bank.fp_ids, bank.fapu)
    enc = FapEncoder(bank, rotations=False)
    targets = [fap_targets(bank, conv, enc, i, d) for i, d in enumerate(truth)]
    skin = bank.skin_vertices if bank.skin_vertices is not None else np.arange(bank.V)
    j_true = max(jitter(truth, skin), 1e-12)
    rows = []
    for name, solver, opts in variants:
        got, dt = solve_sequence(bank, targets, solver, seed=seed, **opts)
        rows.append(_row(name, bank, got, truth, jitter=jitter(got, skin) / j_true, s_per_frame=dt))
    if not floors:
        return rows
    floor = oracle(bank, truth, regions=False)
    rows.append(_row("oracle (best blend)", bank, floor, truth, jitter=jitter(floor, skin) / j_true))
    if bank.meta.get("kind") != "rig":  # a rig bank's floor is exactly 0 already
        for name in FLOOR_LAYOUTS:
            floor = oracle(bank, truth, regions=name)
            rows.append(_row(f"oracle, {name} regions", bank, floor, truth, jitter=jitter(floor, skin) / j_true))
        floor = oracle(bank, truth, regions="4", bounded=False)
        rows.append(_row("oracle, 4 regions, signed", bank, floor, truth, jitter=jitter(floor, skin) / j_true))
    return rows


def fitness_history(bank: Bank, target: FrameTargets, seed: int = 0, generations: int = 70) -> dict:
    """Best fitness per generation of ``ga-paper`` (mean cosine) and ``ga`` (energy) on one target."""
    paper = make_solver("ga-paper", bank, seed=seed, generations=generations, regions="on").solve(target)
    ga = make_solver("ga", bank, seed=seed, generations=generations, polish=0).solve(target)
    return {"ga-paper": paper.info["history"], "ga": ga.info["history"]}


def format_table(rows: list[Row], title: str) -> str:
    """A plain-text table of evaluation rows."""
    head = f"{'method':<34} {'rel err':>8} {'mean':>8} {'p95':>8} {'FP err':>8}"
    has_j = any("jitter" in r.extra for r in rows)
    has_t = any("s_per_frame" in r.extra for r in rows)
    head += (f" {'jitter':>8}" if has_j else "") + (f" {'ms/frame':>9}" if has_t else "")
    lines = [title, head, "-" * len(head)]
    for r in rows:
        line = f"{r.name:<34} {r.rel:>8.3f} {r.mean:>8.4f} {r.p95:>8.4f} {r.fp:>8.4f}"
        if has_j:
            line += f" {r.extra['jitter']:>8.2f}" if "jitter" in r.extra else f" {'':>8}"
        if has_t:
            line += f" {1000 * r.extra['s_per_frame']:>9.3f}" if "s_per_frame" in r.extra else f" {'':>9}"
        lines.append(line)
    return "\n".join(lines)


def truth_sequence(rig_bank: Bank, key_bank: Bank, frames: int = 120, seed: int = 0, hold: int = 12) -> np.ndarray:
    """A ground-truth displacement sequence (F, V, 3) in the rig's own unit space.

    Key frames every ``hold`` frames are a random key expression (the key bank's recipe, in rig
    units) at a random intensity plus a few random extra units, so a key-expression bank cannot
    represent them exactly; between key frames the weights ease smoothly.
    """
    rng = np.random.default_rng(seed)
    names = list(rig_bank.labels)
    keys = np.zeros((frames // hold + 2, len(names)))
    for i in range(1, len(keys)):
        label = key_bank.labels[rng.integers(key_bank.K)]
        for t, w in key_bank.recipes.get(label, {}).items():
            if t in names:
                keys[i, names.index(t)] += w * rng.uniform(0.5, 1.0)
        extra = rng.choice(len(names), 2, replace=False)
        keys[i, extra] += rng.uniform(0.1, 0.4, 2)
    return _eased(rig_bank, keys, frames, hold)


def asymmetric_sequence(rig_bank: Bank, key_bank: Bank, frames: int = 120, seed: int = 0, hold: int = 12) -> np.ndarray:
    """A ground-truth sequence (F, V, 3) of asymmetric expressions: each key frame is one or two one-sided units
    (a random side each, intensity 0.4-1) and, seven times in ten, a two-sided key expression at 0.3-0.8 (a left
    smirk with both brows raised, a wink while speaking). Only units some key expression uses."""
    rng = np.random.default_rng(seed)
    names = list(rig_bank.labels)
    sided = sorted(u[:-2] for u in used_units(rig_bank, key_bank) if u.endswith("_L") and u[:-2] + "_R" in names)
    if not sided:
        raise ValueError(f"rig bank {rig_bank.name!r} has no left/right unit pairs the key expressions use")
    two_sided = [lab for lab in key_bank.labels if key_bank.recipes.get(lab) and _symmetric(key_bank.recipes[lab])]
    keys = np.zeros((frames // hold + 2, len(names)))
    for i in range(1, len(keys)):
        for _ in range(int(rng.integers(1, 3))):
            unit = sided[rng.integers(len(sided))] + ("_L", "_R")[rng.integers(2)]
            keys[i, names.index(unit)] += rng.uniform(0.4, 1.0)
        if two_sided and rng.random() < 0.7:
            label = two_sided[rng.integers(len(two_sided))]
            a = rng.uniform(0.3, 0.8)
            for t, w in key_bank.recipes[label].items():
                if t in names:
                    keys[i, names.index(t)] += w * a
    return _eased(rig_bank, keys, frames, hold)


def new_expression_sequence(rig_bank: Bank, key_bank: Bank, frames: int = 120, seed: int = 0,
                            hold: int = 12) -> np.ndarray:
    """A ground-truth sequence (F, V, 3) of expressions the bank does not contain: each key frame is two or three
    units (intensity 0.4-1) of which no two appear together in any key expression."""
    rng = np.random.default_rng(seed)
    names = list(rig_bank.labels)
    units = used_units(rig_bank, key_bank)
    together = set()
    for recipe in key_bank.recipes.values():
        present = [u for u in recipe if u in units]
        together |= {(a, b) for a in present for b in present}
    keys = np.zeros((frames // hold + 2, len(names)))
    for i in range(1, len(keys)):
        want, chosen = int(rng.integers(2, 4)), []
        for _ in range(50):  # draws that clash with a unit already chosen are skipped
            if len(chosen) == want:
                break
            u = units[rng.integers(len(units))]
            if u not in chosen and all((u, o) not in together for o in chosen):
                chosen.append(u)
        for u in chosen:
            keys[i, names.index(u)] = rng.uniform(0.4, 1.0)
    return _eased(rig_bank, keys, frames, hold)


def used_units(rig_bank: Bank, key_bank: Bank) -> list[str]:
    """The rig bank's units (in its order) that some key expression's recipe uses."""
    used = {t for recipe in key_bank.recipes.values() for t in recipe}
    return [u for u in rig_bank.labels if u in used]


def _symmetric(recipe: dict[str, float]) -> bool:
    """Whether a recipe moves both sides alike (every _L unit has its _R twin at the same weight)."""
    for t, w in recipe.items():
        for a, b in (("_L", "_R"), ("_R", "_L")):
            if t.endswith(a) and abs(recipe.get(t[:-2] + b, 0.0) - w) > 1e-9:
                return False
    return True


def _eased(rig_bank: Bank, keys: np.ndarray, frames: int, hold: int) -> np.ndarray:
    """(F, V, 3) displacements easing (smoothstep) between the unit weights of key frames ``keys`` (N, K), the
    first and last neutral, clipped to [0, 1], one key frame every ``hold`` frames."""
    keys = np.clip(keys, 0.0, 1.0)
    keys[-1] = 0.0
    t = np.arange(frames) / hold
    i0 = np.floor(t).astype(int)
    s = t - i0
    s = s * s * (3 - 2 * s)
    W = keys[i0] * (1 - s)[:, None] + keys[i0 + 1] * s[:, None]
    return (W @ rig_bank.disp.reshape(rig_bank.K, -1)).reshape(frames, rig_bank.V, 3)


SEQUENCES = {"sequence": truth_sequence, "asymmetric": asymmetric_sequence, "new expressions": new_expression_sequence}


def check_frames(frames, where: str = "frames") -> int:
    """The length of a ground-truth sequence: a whole number, 1 to :data:`MAX_FRAMES` (ConfigError naming ``where``)."""
    from ..errors import ConfigError

    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or not 1 <= frames <= MAX_FRAMES:
        raise ConfigError(f"{where}: expected a whole number of frames, 1 to {MAX_FRAMES}, got {frames!r}")
    return int(frames)


def check_seeds(seeds, where: str = "seeds") -> list[int]:
    """Seeds for :func:`seed_check`: 1 to :data:`MAX_SEEDS` non-negative whole numbers (ConfigError naming
    ``where``)."""
    from ..errors import ConfigError

    seeds = list(seeds)
    if not 1 <= len(seeds) <= MAX_SEEDS:
        raise ConfigError(f"{where}: expected 1 to {MAX_SEEDS} seeds, got {len(seeds)}")
    for x in seeds:
        if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 0:
            raise ConfigError(f"{where}: expected non-negative whole numbers, got {x!r}")
    return [int(x) for x in seeds]


def _check_size(frames: int, bank: Bank, what: str) -> None:
    """ConfigError when a sequence of ``frames`` on ``bank`` would not fit :data:`MAX_SEQUENCE_BYTES`."""
    from ..errors import ConfigError

    need = frames * bank.V * 3 * 8
    if need > MAX_SEQUENCE_BYTES:
        most = max(MAX_SEQUENCE_BYTES // (bank.V * 3 * 8), 1)
        raise ConfigError(f"{what}: {frames} frames of {bank.V} vertices need {need / 2 ** 20:.0f} MiB per sequence: "
                          f"expected at most {MAX_SEQUENCE_BYTES // 2 ** 20} MiB ({most} frames on this bank)")


def _tick(progress, phase: str, done: int, total: int) -> int:
    """Report ``done`` of ``total`` frames evaluated to ``progress`` (a Progress-style callable, or None)."""
    if progress is not None:
        progress(phase, done, total)
    return done


def rig_banks(spec: str) -> tuple:
    """A rig by its word and its two evaluation banks: (rig, rig-unit bank, key-expression bank)."""
    from ..bank.bank import build_bank
    from ..bank.sources import load_rig

    rig = load_rig(spec)
    return rig, build_bank(rig, "rig"), build_bank(rig, "default")


def seed_check(rig_specs: list[str], seeds: list[int], frames: int = 120,
               json_path: str | None = None, progress=None) -> tuple[dict, str]:
    """The default (``ga``) against the old default on each rig's key-expression bank, on each of
    :data:`SEQUENCES` drawn with each seed: error ratio and jitter per seed, their mean and worst; returns
    (data, text). The residual step's constants were chosen on seeds 0-4 at most (the README says which), so
    seeds beyond them are the held-out check."""
    # progress: called as progress("seeds", frames evaluated, frames in all), e.g. fapstream.util.progress.Progress
    frames, seeds = check_frames(frames), check_seeds(seeds)
    pair = [v for v in VARIANTS if v[0] in ("ga", OLD_DEFAULT)]
    data: dict = {"frames": frames, "seeds": list(seeds), "rigs": {}}
    total, done = len(rig_specs) * len(SEQUENCES) * len(seeds) * frames, 0
    head = f"{'rig':<14} {'sequence':<16}" + "".join(f" {'seed ' + str(s):>13}" for s in seeds)
    head += f" {'mean':>6} {'worst':>6} {'max jit':>7}"
    lines = [f"seed check: error of ga (default) / error of {OLD_DEFAULT!r}, key-expression banks "
             f"({frames} frames); in brackets ga's jitter relative to the truth's", head, "-" * len(head)]
    for spec in rig_specs:
        rig, rb, kb = rig_banks(spec)
        _check_size(frames, kb, f"rig {spec}")
        entry = {}
        for name, make in SEQUENCES.items():
            per_seed = []
            for s in seeds:
                rows = {r.name: r for r in sequence_eval(kb, make(rb, kb, frames, s), pair, seed=s, floors=False)}
                new, old = rows["ga"], rows[OLD_DEFAULT]
                per_seed.append({"seed": s, "ga": new.rel, "old": old.rel, "ratio": new.rel / max(old.rel, 1e-12),
                                 "jitter": new.extra["jitter"], "old_jitter": old.extra["jitter"]})
                done = _tick(progress, "seeds", done + frames, total)
            ratios = [x["ratio"] for x in per_seed]
            entry[name] = {"per_seed": per_seed, "mean_ratio": float(np.mean(ratios)),
                           "worst_ratio": float(np.max(ratios)), "worst_jitter": max(x["jitter"] for x in per_seed)}
            cells = "".join(f" {x['ratio']:>6.2f} ({x['jitter']:>4.2f})" for x in per_seed)
            lines.append(f"{rig.name:<14} {name:<16}{cells} {np.mean(ratios):>6.2f} {np.max(ratios):>6.2f} "
                         f"{entry[name]['worst_jitter']:>7.2f}")
        data["rigs"][rig.name] = entry
    _write_json(data, json_path)
    return data, "\n".join(lines)


def plot_history(histories: dict, path: str, title: str = "GA fitness over generations") -> None:
    """Write a small line chart (PNG) of best fitness per generation; one line per region of ga-paper."""
    from PIL import Image, ImageDraw

    W, H, m = 640, 400, 56
    img = Image.new("RGB", (W, H), "white")
    dr = ImageDraw.Draw(img)
    hist = np.asarray(histories["ga-paper"])
    lo, hi = min(0.8, np.floor(float(hist.min()) * 10) / 10), 1.0
    G = hist.shape[1] - 1
    dr.rectangle([m, m // 2, W - m // 2, H - m], outline="black")
    for k in range(6):
        y = H - m - k * (H - 1.5 * m) / 5
        dr.line([m - 4, y, m, y], fill="black")
        dr.text((6, y - 6), f"{lo + k * (hi - lo) / 5:.2f}", fill="black")
    for g in range(0, G + 1, 10):
        x = m + g * (W - 1.5 * m) / G
        dr.line([x, H - m, x, H - m + 4], fill="black")
        dr.text((x - 6, H - m + 8), str(g), fill="black")
    colours = ["#c0392b", "#2471a3", "#229954", "#b7950b"]
    names = ("upper left", "upper right", "lower left", "lower right") if len(hist) == 4 else ("face",)
    for r, h in enumerate(hist):
        pts = [(m + g * (W - 1.5 * m) / G, H - m - (v - lo) / (hi - lo) * (H - 1.5 * m)) for g, v in enumerate(h)]
        dr.line(pts, fill=colours[r % 4], width=2)
        dr.text((W - 170, H - m - 80 + 16 * r), f"region {names[r]}", fill=colours[r % 4])
    dr.text((m, 8), title, fill="black")
    dr.text((W // 2 - 60, H - 20), "generation", fill="black")
    dr.text((6, H - 20), "best fitness = mean cos(angle)", fill="black")
    img.save(path)


def run_evaluation(rig_specs: list[str], frames: int = 120, seed: int = 0, loo: bool = True,
                   json_path: str | None = None, plot_path: str | None = None, progress=None) -> tuple[dict, str]:
    """The whole evaluation on each rig's two banks (rig units, key expressions), on each of :data:`SEQUENCES`;
    returns (data, text). ``progress``: called as ``progress("eval", frames evaluated, frames in all)``."""
    frames = check_frames(frames)
    check_plot_path(plot_path)
    data: dict = {"frames": frames, "seed": seed, "rigs": {}}
    text = []
    # per rig and bank: the three sequences and the warm start
    total, done = len(rig_specs) * 2 * (len(SEQUENCES) + 1) * frames, 0
    for spec in rig_specs:
        rig, rb, kb = rig_banks(spec)
        _check_size(frames, rb, f"rig {spec}")
        truths = {name: make(rb, kb, frames, seed) for name, make in SEQUENCES.items()}
        truth = truths["sequence"]
        entry = {}
        for kind, bank in (("rig bank", rb), ("key-expression bank", kb)):
            title = f"{rig.name}: {kind} (K={bank.K}, V={bank.V}, P={bank.P})"
            part = {}
            if loo:
                rows = leave_one_out(bank, seed=seed)
                part["leave_one_out"] = [r.as_dict() for r in rows]
                text.append(format_table(rows, f"{title}: leave-one-out"))
            for name, seq in truths.items():
                rows = sequence_eval(bank, seq, seed=seed)
                part[name.replace(" ", "_")] = [r.as_dict() for r in rows]
                label = name if name == "sequence" else f"{name} sequence"
                text.append(format_table(rows, f"{title}: {frames}-frame {label}, jitter relative to the truth's"))
                done = _tick(progress, "eval", done + frames, total)
            rows = sequence_eval(bank, truth, WARM_VARIANTS, seed=seed, floors=False)
            done = _tick(progress, "eval", done + frames, total)
            part["warm_start"] = [r.as_dict() for r in rows]
            text.append(format_table(rows, f"{title}: warm start"))
            entry[kind] = part
        data["rigs"][rig.name] = entry
        if plot_path and spec == rig_specs[0]:
            conv = FapToMotion(kb.fp_ids, kb.fapu)
            enc = FapEncoder(kb, rotations=False)
            # the frame that moves every region most (the weakest region's motion, maximised)
            motion = np.linalg.norm(truth, axis=2) @ kb.regions  # (F, R)
            frame = int(np.argmax(motion.min(axis=1)))
            target = fap_targets(kb, conv, enc, 0, truth[frame])
            data["fitness_frame"] = frame
            hist = fitness_history(kb, target, seed=seed)
            plot_history(hist, plot_path, f"ga-paper on the {rig.name} key-expression bank: best fitness")
            data["fitness_history"] = {k: np.asarray(v).tolist() for k, v in hist.items()}
    _write_json(data, json_path)
    return data, "\n\n".join(text)


def check_plot_path(path: str | None) -> None:
    """ConfigError unless the fitness plot's path (when given) names a PNG file."""
    from ..errors import ConfigError

    if path is not None and not str(path).lower().endswith(".png"):
        raise ConfigError(f"plot {path}: expected a .png path (the plot is written as PNG)")


def _write_json(data: dict, path: str | None) -> None:
    """Write evaluation data as JSON, atomically (nothing half-written), when a path is given."""
    if not path:
        return
    import json

    from ..util.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)


def _member_shape(path: str, name: str) -> tuple:
    """The shape of array ``name`` in an .npz, from its header alone (nothing is decompressed)."""
    import zipfile

    from ..errors import FapstreamError

    try:
        with zipfile.ZipFile(path) as zf:
            try:
                member = zf.open(name + ".npy")
            except KeyError:
                raise FapstreamError(f"{path}: expected an array {name!r} (frames x vertices x 3)") from None
            with member as f:
                major, _ = np.lib.format.read_magic(f)
                read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
                shape, _, _ = read(f)
    except FapstreamError:
        raise
    except Exception as e:  # not a zip, a bad header
        raise FapstreamError(f"{path}: not a readable .npz with an array {name!r} ({one_line(e, 160)})") from None
    return tuple(shape)


def truth_evaluation(meshes: str, bank: Bank, seed: int = 0, json_path: str | None = None) -> tuple[dict, str]:
    """Accuracy, jitter and warm start of every solver on a ground-truth mesh sequence (.npz ``positions``)."""
    import os

    from ..errors import FapstreamError

    if not os.path.isfile(meshes):
        raise FapstreamError(f"{meshes}: no such file")
    shape = _member_shape(meshes, "positions")
    if len(shape) != 3 or tuple(shape[1:]) != (bank.V, 3):
        raise FapstreamError(f"{meshes}: member 'positions' is {shape}; bank {bank.name!r} needs "
                             f"(frames, {bank.V}, 3)")
    if shape[0] == 0:
        raise FapstreamError(f"{meshes}: member 'positions' has 0 frames: expected at least 1")
    if shape[0] > MAX_FRAMES:
        raise FapstreamError(f"{meshes}: member 'positions' has {shape[0]} frames: expected at most {MAX_FRAMES}")
    _check_size(shape[0], bank, meshes)  # before reading it: a small compressed file can expand to gigabytes
    try:
        with np.load(meshes, allow_pickle=False) as z:
            pos = np.asarray(z["positions"], np.float64)
    except Exception as e:
        raise FapstreamError(f"{meshes}: member 'positions' is not readable ({one_line(e, 160)})") from None
    bad = ~np.isfinite(pos).all(axis=(1, 2))
    if bad.any():
        raise FapstreamError(f"{meshes}: member 'positions' holds NaN or infinite values (frame "
                             f"{int(np.argmax(bad))}): expected finite coordinates")
    truth = pos - bank.neutral[None]
    rows = sequence_eval(bank, truth, seed=seed, floors=True)
    warm = sequence_eval(bank, truth, WARM_VARIANTS, seed=seed, floors=False)
    data = {"meshes": os.path.abspath(meshes), "bank": bank.name, "frames": len(truth),
            "sequence": [r.as_dict() for r in rows], "warm_start": [r.as_dict() for r in warm]}
    text = (format_table(rows, f"{meshes} on bank {bank.name} ({len(truth)} frames), jitter relative to the truth's")
            + "\n\n" + format_table(warm, "warm start"))
    _write_json(data, json_path)
    return data, text
