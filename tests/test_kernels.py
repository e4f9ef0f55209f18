"""The solver kernels and the mesh blend run compiled (numba) or as their numpy mirrors: both give
bit-identical results (random problems with their edge cases, real frames of the built-in bank,
whole solver streams), and the dispatcher picks the mirror on a cold numba cache, starts one
background compile that warms it, and picks the compiled kernels once the cache is warm."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fapstream.bank import blend
from fapstream.solvers import jit
from fapstream.solvers import kernels_np as npk

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = sorted((ROOT / "samples").glob("*.fap"))


@pytest.fixture(scope="module")
def nb():
    """The compiled kernels (compiled into, or loaded from, this run's numba cache)."""
    from fapstream.solvers import kernels

    kernels.compile_all()
    blend.compiled(load_only=False)
    return kernels


@pytest.fixture(scope="module")
def bank(default_bank):
    return default_bank


def same(a, b) -> bool:
    """Bit-identical: the same shape, dtype and bytes (stricter than array_equal: -0.0 is not +0.0)."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    return np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()


def run_both(nb, name, args):
    """Run kernel ``name`` compiled and mirrored on copies of args; assert every output and every array
    it writes to are bit-identical. Returns the compiled outputs."""
    a1, a2 = copy.deepcopy(args), copy.deepcopy(args)
    out1 = getattr(nb, name)(*a1)
    out2 = getattr(npk, name)(*a2)
    assert same(out1, out2), f"{name}: outputs differ"
    for i, (x, y) in enumerate(zip(a1, a2, strict=True)):
        if isinstance(x, np.ndarray):
            assert same(x, y), f"{name}: argument {i} written differently"
    return out1


# -- random problems -----------------------------------------------------------------------------------


def ga_problem(rng, R, K, G=70, n_elites=3, reseed=True, sweeps=30, Ek=3, wmax=1.0, zero_region=False,
               sparse=False):
    """Random arguments of ga_kernel shaped like the solver's (Q positive definite, sparse elites).

    ``sparse``: many exact zeros in Q and c, and -0.0 among the elites' zeros (the signed-zero cases).
    """
    M = max(2 * K, 4)
    A = rng.normal(size=(R, M, K)) * rng.uniform(0.1, 2.0, size=(R, 1, K))
    if sparse:
        A *= rng.random(A.shape) < 0.25
    Q = np.ascontiguousarray(np.transpose(A, (0, 2, 1)) @ A + 1e-3 * np.eye(K))
    t = rng.normal(size=(R, M))
    c = np.einsum("rmk,rm->rk", A, t)
    e0 = (t * t).sum(axis=1)
    if zero_region:  # a region with nothing to match: zero targets
        c[0] = 0.0
        e0[0] = 0.0
    elites = np.where(rng.random((R, max(n_elites, 1), K)) < 0.3, rng.uniform(0, wmax, (R, max(n_elites, 1), K)), 0.0)
    elites[..., 0] = np.where(rng.random((R, max(n_elites, 1))) < 0.5, wmax, elites[..., 0])  # some at the bound
    if sparse:
        elites[(elites == 0) & (rng.random(elites.shape) < 0.5)] = -0.0
    u = rng.random((R, G, 3))
    u[:, :1] = 0.0  # the picks' edges: u = 0 and u just below 1
    u[:, 1:2] = np.nextafter(1.0, 0.0)
    block = rng.random((R, G, 2 * K), dtype=np.float32)
    alpha = np.ascontiguousarray(-0.25 + 1.5 * block[:, :, :K])
    v = block[:, :, K:] * K
    mut = np.where(v < 1.0, (2.0 * v - 1.0) * (np.sqrt(3.0) * 0.1 * wmax), 0.0)
    hist = np.zeros((R, G + 1))
    keep = np.zeros((R, Ek, K))
    return [Q, c, e0, elites, n_elites, reseed, u, alpha, mut, wmax, sweeps, hist, keep]


GA_CASES = [
    dict(R=4, K=38),
    dict(R=1, K=38),
    dict(R=4, K=38, zero_region=True),
    dict(R=4, K=12, reseed=False, n_elites=5, Ek=12 + 1 + 5),  # warm "population": more slots than members
    dict(R=4, K=1, n_elites=0),  # two members (one entry + neutral): too few to breed
    dict(R=2, K=2, n_elites=0),  # three members: the smallest tournament
    dict(R=4, K=6, G=0),
    dict(R=3, K=20, sweeps=0, Ek=1),
    dict(R=4, K=38, wmax=0.5, n_elites=1),
    dict(R=2, K=5, reseed=False, n_elites=0),  # no population at all
    dict(R=4, K=38, sparse=True),
    dict(R=4, K=10, sparse=True, reseed=False, n_elites=4, Ek=4),
]


@pytest.mark.parametrize("case", GA_CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
@pytest.mark.parametrize("seed", [0, 1])
def test_ga_kernel_numpy_equals_compiled_on_random_problems(nb, case, seed):
    rng = np.random.default_rng(seed)
    args = ga_problem(rng, **case)
    best, best_e = run_both(nb, "ga_kernel", args)
    assert np.isfinite(best_e).all()


def paper_problem(rng, R, N, P, K=None, G=70, sizes=None, wcap=2.0, zero_targets=0):
    """Random arguments of paper_ga_kernel shaped like the solver's."""
    K = K or N
    T = rng.normal(size=(P, 3))
    T[:zero_targets] = 0.0  # FPs whose target is the zero vector
    tnorm = np.linalg.norm(T, axis=1)
    insub = np.ascontiguousarray((rng.random((R, P)) < 0.6).astype(np.float64))
    valid = insub * (tnorm > 0)[None, :]
    tlen = (insub * tnorm[None, :]).sum(axis=1)
    fpm = rng.normal(size=(K, P, 3)) * (rng.random((K, P, 1)) < 0.7)
    W = np.zeros((R, N, K))
    sizes = np.asarray(sizes if sizes is not None else [N] * R, np.int64)
    for r in range(R):
        W[r, np.arange(sizes[r]), rng.permutation(K)[:sizes[r]]] = 1.0
    F = np.ascontiguousarray((W.reshape(R * N, K) @ fpm.reshape(K, -1)).reshape(R, N, P, 3))
    u = rng.random((R, G, 3))
    hist = np.zeros((R, G + 1))
    return [W, F, sizes, T, tnorm, valid, insub, tlen, u, wcap, hist]


PAPER_CASES = [
    dict(R=4, N=38, P=84),
    dict(R=1, N=38, P=84),
    dict(R=4, N=10, P=20, sizes=[0, 1, 2, 3]),  # too few members to breed, and the smallest tournament
    dict(R=4, N=12, P=30, zero_targets=30),  # all targets zero: nothing valid, nothing to match
    dict(R=4, N=12, P=30, zero_targets=10),
    dict(R=2, N=20, P=1),
    dict(R=4, N=16, P=40, wcap=0.3),  # the rescale cap binds
    dict(R=4, N=8, P=12, G=0),
]


@pytest.mark.parametrize("case", PAPER_CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
@pytest.mark.parametrize("seed", [0, 1])
def test_paper_ga_kernel_numpy_equals_compiled_on_random_problems(nb, case, seed):
    rng = np.random.default_rng(seed)
    run_both(nb, "paper_ga_kernel", paper_problem(rng, **case))


@pytest.mark.parametrize("seed", range(6))
def test_box_qp_numpy_equals_compiled(nb, seed):
    rng = np.random.default_rng(seed)
    K = [1, 3, 10, 38, 38, 25][seed]
    A = rng.normal(size=(2 * K + 2, K))
    Q = np.ascontiguousarray(A.T @ A + 1e-4 * np.eye(K))
    for c, w0 in [
        (A.T @ rng.normal(size=2 * K + 2), rng.uniform(-0.5, 1.5, K)),  # a generic start, outside the box
        (-np.abs(rng.normal(size=K)) - 1.0, np.zeros(K)),  # every variable held at 0 from the start
        (Q @ np.full(K, 3.0), np.ones(K)),  # every variable held at wmax from the start
        (A.T @ rng.normal(size=2 * K + 2), np.zeros(K)),
    ]:
        for iters in (0, 1, 30):
            it = run_both(nb, "box_qp", [Q, np.ascontiguousarray(c), np.ascontiguousarray(w0), 1.0, iters, 1e-13])
            assert 0 <= it <= iters


def test_small_kernels_numpy_equal_compiled(nb):
    rng = np.random.default_rng(3)
    for n in range(3, 12):
        for u in rng.random((40, 3)).tolist() + [[0.0, 0.0, 0.0], [np.nextafter(1.0, 0.0)] * 3]:
            assert run_both(nb, "pick3", [np.array(u), n]) == npk.pick3(np.array(u), n)
    for P in (1, 5, 84):
        F = rng.normal(size=(P, 3))
        F[: P // 3] = 0.0  # FPs the candidate does not move
        T = rng.normal(size=(P, 3))
        T[-1] = 0.0
        tnorm = np.linalg.norm(T, axis=1)
        for valid in ((tnorm > 0) * 1.0, np.zeros(P), (rng.random(P) < 0.5) * (tnorm > 0)):
            run_both(nb, "fitness", [F, T, tnorm, valid.astype(np.float64)])
            run_both(nb, "length_sum", [F, valid.astype(np.float64)])
        # a valid FP with a zero target: both raise, as the kernel's Python semantics do
        for module in (nb, npk):
            with pytest.raises(ZeroDivisionError):
                module.fitness(F + 1.0, T, tnorm, np.ones(P))


# -- the blend -----------------------------------------------------------------------------------------


def blend_case(rng, K, V, R, dtype, n_used, start=0.0):
    disp = rng.normal(size=(K, V, 3)).astype(np.float32)
    regions = rng.random((V, R)) * (rng.random((V, R)) < 0.6)
    regions[regions.sum(axis=1) == 0, 0] = 1.0
    regions = np.ascontiguousarray(regions / regions.sum(axis=1, keepdims=True), np.float32)
    w = np.where(rng.random((R, K)) < 0.4, rng.normal(size=(R, K)), 0.0).astype(dtype)
    w[(w == 0) & (rng.random((R, K)) < 0.3)] = -0.0  # a weight of -0.0 is no weight either
    used = np.sort(rng.choice(K, n_used, replace=False)).astype(np.int64)
    out = np.full((V, 3), start, dtype)
    return [disp, regions, w, used, out]


def run_blend(args):
    a1, a2 = copy.deepcopy(args), copy.deepcopy(args)
    blend.compiled(load_only=False)(*a1)
    blend.blend_regions_np(*a2)
    assert same(a1[4], a2[4])
    return a1[4]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("R", [1, 4])
def test_blend_numpy_equals_compiled(nb, dtype, R):
    rng = np.random.default_rng(R)
    for K, V, n_used in ((10, 500, 4), (38, 2000, 38), (5, 1, 1), (6, 100, 0)):
        run_blend(blend_case(rng, K, V, R, dtype, n_used))
    args = blend_case(rng, 12, 300, R, dtype, 6, start=0.25)  # out is added to, not overwritten
    args[2][:, args[3][0]] = 0.0  # a used entry with no weight anywhere
    out = run_blend(args)
    assert np.isfinite(out).all()


def test_blend_numpy_equals_compiled_with_non_finite_data(nb):
    rng = np.random.default_rng(9)
    args = blend_case(rng, 8, 200, 4, np.float64, 5)
    k = int(args[3][0])
    args[2][:, k] = 0.0
    args[2][1, k] = 1.0
    zero = np.flatnonzero(args[1][:, 1] == 0)
    args[0][k, zero[0]] = np.inf  # 0 * inf where the loop skips the entry: it must stay out
    args[0][k, np.flatnonzero(args[1][:, 1] > 0)[0], 1] = np.nan
    run_blend(args)


# -- real frames ---------------------------------------------------------------------------------------


def sample_targets(bank, limit=40):
    from fapstream.mpeg4 import read_fap
    from fapstream.mpeg4.motion import FapToMotion

    conv = FapToMotion(bank.fp_ids, bank.fapu)
    out = []
    for path in SAMPLES:
        out += [conv(f) for f in read_fap(path).frames[:limit]]
    return out


class Recorder:
    """A kernel module that runs the compiled kernels and keeps a copy of every call's arguments."""

    def __init__(self, module):
        self.module, self.calls = module, []

    def __getattr__(self, name):
        fn = getattr(self.module, name)

        def call(*args):
            self.calls.append((name, copy.deepcopy(args)))
            return fn(*args)

        return call


@pytest.mark.slow
@pytest.mark.parametrize("name, options", [("ga", {}), ("ga", {"warm": "population"}), ("ga", {"regions": "off"}),
                                           ("ga-paper", {}), ("ga-paper", {"warm": "population"})])
def test_kernels_agree_on_real_frames_of_the_builtin_bank(nb, bank, name, options, monkeypatch):
    from fapstream.solvers.base import make_solver

    rec = Recorder(nb)
    monkeypatch.setattr(jit, "_chosen", {"path": "compiled", "module": rec, "why": "test"})
    solver = make_solver(name, bank, seed=0, **options)
    for t in sample_targets(bank, limit=25):
        solver.solve(t)
    assert len(rec.calls) > 50
    for kernel, args in rec.calls:
        run_both(nb, kernel, args)


def test_blend_agrees_on_real_solutions(nb, bank):
    from fapstream.solvers.base import make_solver

    jit.use("compiled")
    solver = make_solver("ga", bank, seed=0)
    sols = [solver.solve(t).weights for t in sample_targets(bank, limit=10)[::3]]
    for w in sols:
        for dtype in (np.float64, np.float32):
            ww = w.astype(dtype)
            used = np.flatnonzero(np.any(ww != 0, axis=0)).astype(np.int64)
            regions = bank.regions if w.shape[0] > 1 else np.ones((bank.V, 1), np.float32)
            run_blend([bank.disp, regions, ww, used, np.zeros((bank.V, 3), dtype)])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ga", "ga-paper"])
def test_whole_solvers_identical_under_numpy_and_compiled(nb, bank, name):
    """Within one process, switching paths with jit.use: every frame's weights and diagnostics."""
    from fapstream.solvers.base import make_solver

    targets = sample_targets(bank, limit=30)
    runs = {}
    try:
        for path in ("compiled", "numpy"):
            jit.use(path)
            s = make_solver(name, bank, seed=3)
            sols = [s.solve(t) for t in targets]
            runs[path] = sols, [s.positions(x) for x in sols[::7]]
    finally:
        jit.use("compiled")
    (a, pa), (b, pb) = runs["compiled"], runs["numpy"]
    assert any(x.weights.any() for x in a)
    for x, y in zip(a, b, strict=True):
        assert same(x.weights, y.weights)
        for key in ("history", "energy", "fitness"):
            if key in x.info:
                assert same(x.info[key], y.info[key])
    assert all(same(x, y) for x, y in zip(pa, pb, strict=True))


STREAM_SCRIPT = """
import hashlib, json, sys
import numpy as np
from fapstream.bank.sources import load_bank
from fapstream.mpeg4 import read_fap
from fapstream.mpeg4.motion import FapToMotion
from fapstream.solvers import jit
from fapstream.solvers.base import make_solver

bank = load_bank("default")
conv = FapToMotion(bank.fp_ids, bank.fapu)
frames = read_fap(sys.argv[1]).frames
out = {"path": jit.path()}
for name in ("ga", "ga-paper"):
    s = make_solver(name, bank, seed=0)
    w = np.stack([s.solve(conv(f)).weights for f in frames])
    pos = np.stack([s.bank.positions(x, np.float32) for x in w[::9]])  # the bank in the solver's layout
    out[name] = [hashlib.sha256(w.tobytes()).hexdigest(), hashlib.sha256(pos.tobytes()).hexdigest(), float(w.sum())]
out["blend"] = __import__("fapstream.bank.blend", fromlist=["path"]).path()
print(json.dumps(out))
"""


def run_python(code, *args, env=None, timeout=900):
    """Run code in a fresh interpreter with env on top of this one's (FAPSTREAM_KERNELS unset unless given);
    its stdout's last line, as JSON."""
    res = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                         env=child_env(env), timeout=timeout, cwd=str(ROOT))
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def child_env(env):
    full = dict(os.environ)
    full.pop("FAPSTREAM_KERNELS", None)
    full.update(env or {})
    return full


@pytest.mark.slow
def test_sample_stream_identical_under_the_env_var(nb):
    """The real switch, FAPSTREAM_KERNELS, in fresh processes: the same weights and meshes, bit for bit."""
    fap = ROOT / "samples" / "speech.fap"
    a = run_python(STREAM_SCRIPT, fap, env={"FAPSTREAM_KERNELS": "compiled"})
    b = run_python(STREAM_SCRIPT, fap, env={"FAPSTREAM_KERNELS": "numpy"})
    assert (a["path"], a["blend"], b["path"], b["blend"]) == ("compiled", "compiled", "numpy", "numpy")
    assert a["ga"] == b["ga"]
    assert a["ga-paper"] == b["ga-paper"]
    assert a["ga"][2] > 0


# -- the dispatcher ------------------------------------------------------------------------------------


PROBE = """
import json, os, sys, time
from fapstream.solvers import jit
path, why = jit.path(), jit.reason()
from fapstream.bank import blend
out = {"path": path, "why": why, "numba": "numba" in sys.modules, "blend": blend.path(),
       "marker": str(jit.marker_path()), "lock": jit.background_running()}
if "wait" in sys.argv[1:] and "(pid " in why:
    # outlive the background compile: when it ends, this process must reap it (no zombie left)
    pid = int(why.split("(pid ")[1].split(")")[0])
    out["finished"] = jit.wait_for_background(900)
    end = time.monotonic() + 5
    state = "?"
    while time.monotonic() < end:
        try:
            state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            state = "reaped"
            break
        time.sleep(0.05)
    out["child"] = state
print(json.dumps(out))
"""

BLEND_ONLY = """
import json, sys
import numpy as np
from fapstream.bank.sources import load_bank
from fapstream.bank import blend
bank = load_bank("default")
w = np.zeros((4, bank.K)); w[:, 3] = 0.5
bank.positions(w, np.float32)
from fapstream.solvers import jit
print(json.dumps({"blend": blend.path(), "lock": jit.background_running()}))
"""


def cache_files(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*.nb[ic]")}


def wait_until(pred, timeout=900.0):
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.1)


def scheduler_of(pid: int):
    try:
        return os.sched_getscheduler(pid)
    except OSError:
        return None


@pytest.mark.slow
def test_dispatcher_cold_numpy_then_background_compile_then_warm(tmp_path, monkeypatch):
    cache = tmp_path / "numba-cache"
    env = {"NUMBA_CACHE_DIR": str(cache), "FAPSTREAM_KERNELS": "auto"}
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))  # so this process's jit helpers look at the same folder

    # a blend alone, cold: the mirror, and the bank layer starts no compile
    assert run_python(BLEND_ONLY, env=env) == {"blend": "numpy", "lock": False}

    # a marker left over a cache numba does not hold (emptied, or stale) is not trusted: the mirror, the
    # marker removed, and one background compile, which the process (outliving it) reaps when it ends
    marker = jit.marker_path()
    marker.write_text("{}")
    first = subprocess.Popen([sys.executable, "-c", PROBE, "wait"], stdout=subprocess.PIPE, text=True,
                             env=child_env(env), cwd=str(ROOT))
    wait_until(lambda: jit.background_running() or first.poll() is not None, timeout=120)
    assert jit.background_running()

    # a second process meanwhile: the mirror without even importing numba (no marker), and no second compile
    again = run_python(PROBE, env=env)
    assert again["path"] == "numpy", again
    assert again["blend"] == "numpy", again
    assert not again["numba"], again
    assert "running" in again["why"], again["why"]
    assert again["lock"], again["why"]

    out, _ = first.communicate(timeout=900)
    cold = json.loads(out.strip().splitlines()[-1])
    assert cold["path"] == "numpy", cold
    assert "cold" in cold["why"], cold
    assert "(pid " in cold["why"], cold
    assert cold["finished"], cold
    assert cold["child"] == "reaped", cold
    assert marker.is_file()
    assert json.loads(marker.read_text())["numba"]  # rewritten by the compile
    before = cache_files(cache)
    assert any("ga_kernel" in p.name for p in before)
    assert any("blend" in p.name for p in before)

    # warm: the compiled kernels, loaded from the cache; nothing is compiled or written
    warm = run_python(PROBE, env=env)
    assert warm["path"] == "compiled", warm
    assert warm["blend"] == "compiled", warm
    assert warm["numba"], warm
    assert not warm["lock"]
    assert cache_files(cache) == before
    assert run_python(BLEND_ONLY, env=env) == {"blend": "compiled", "lock": False}

    # the env var overrides: numpy never touches numba; compiled on a warm cache compiles nothing
    forced = run_python(PROBE, env={**env, "FAPSTREAM_KERNELS": "numpy"})
    assert forced["path"] == "numpy"
    assert not forced["numba"]
    assert forced["blend"] == "numpy"
    forced = run_python(PROBE, env={**env, "FAPSTREAM_KERNELS": "compiled"})
    assert forced["path"] == "compiled"
    assert cache_files(cache) == before


def test_background_compile_runs_at_idle_priority(tmp_path, monkeypatch):
    """Checked on a process that fails at once (no numba cache is written): the priority is set first."""
    cache = tmp_path / "numba-cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path / "shadow") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # a numba that cannot compile: the background process must record the failure, at idle priority
    shadow = tmp_path / "shadow" / "numba"
    shadow.mkdir(parents=True)
    import importlib.util

    real = Path(importlib.util.find_spec("numba").origin).with_name("_version.py")
    (shadow / "_version.py").write_bytes(real.read_bytes())  # the same cache key as the real numba's
    (shadow / "__init__.py").write_text("import os, time\n"
                                        "open(os.environ['PRIORITY_FILE'], 'w').write(str(os.sched_getscheduler(0)))\n"
                                        "raise ImportError('no numba here')\n")
    monkeypatch.setenv("PRIORITY_FILE", str(tmp_path / "priority"))
    pid = jit.start_background_compile()
    assert pid
    assert jit.wait_for_background(timeout=120)
    assert int((tmp_path / "priority").read_text()) == os.SCHED_IDLE
    failed = jit.marker_path().with_suffix(".failed")
    assert "no numba here" in failed.read_text()
    assert not jit.marker_path().is_file()
    assert jit.start_background_compile() is None  # a failure for these sources is not retried


def test_dispatcher_rejects_an_unknown_mode(monkeypatch):
    monkeypatch.setenv("FAPSTREAM_KERNELS", "fast")
    from fapstream.errors import ConfigError

    with pytest.raises(ConfigError, match="FAPSTREAM_KERNELS"):
        jit.mode()
