"""``ga``: the project's recommended genetic algorithm (the default solver).

Same skeleton as the paper (a population seeded from the bank, three-way tournaments, the worst of
three replaced by an offspring of the other two, the best ever seen kept), with operators that
measurably help (see the README's evaluation):

- fitness is the region's least-squares FP error (direction *and* length), not the cosine alone;
- blend crossover with a random factor per weight (BLX-0.25) and sparse Gaussian mutation;
- the offspring is rescaled to its least-squares-optimal length (the paper's "match the target's
  length", done so it cannot explode), and weights stay in [0, wmax];
- the worst is replaced only by a better offspring (elitist steady state);
- the best is refined by bounded least squares (projected coordinate descent), a memetic step:
  the problem is convex, so this reaches the optimum the search found the basin of;
- warm start: a frame starts from the previous frame's best few individuals (elites) plus the bank
  members re-inserted, which keeps the diversity needed to follow a new expression; carrying the
  whole population over makes it collapse onto one blend (measured: twice the error).
"""

from __future__ import annotations

import numpy as np

from . import jit
from .base import Param, Problem, Solver, register
from .lsq import normal_equations

# the prior toward few entries where a frame leaves a region's FAPs open (see solvers.lsq); measured on the
# samples' brow raises, which leave the brows' squeeze unsent: the README's evaluation sends every FAP, so
# there it changes nothing
SPARSITY = 0.6


@register
class GASolver(Solver):
    """The recommended GA: least-squares fitness, blend crossover, mutation, elitism, LSQ polish, warm start."""

    name = "ga"
    params = {**Solver.params, "generations": Param(int, 1, 10_000), "elites": Param(int, 0, 64),
              "warm": Param(str, choices=("elite", "none", "population")), "polish": Param(int, 0, 1000),
              "ridge": Param(float, 0.0, 1e6), "smooth": Param(float, 0.0, 1e6), "mutation": Param(float, 0.0, 10.0),
              "wmax": Param(float, 1e-6, 100.0), "sparsity": Param(float, 0.0, 10.0)}

    def __init__(self, bank, seed: int = 0, regions="auto", generations: int = 70, elites: int = 3,
                 warm: str = "elite", polish: int = 30, ridge: float = 1e-5, smooth: float = 0.0,
                 mutation: float = 0.1, wmax: float = 1.0, residual: str = "auto", sparsity: float = SPARSITY,
                 **shared):
        if warm not in ("elite", "none", "population"):
            raise ValueError(f"warm must be elite, population or none, got {warm!r}")
        self.generations, self.elites, self.warm = int(generations), int(elites), warm
        self.polish, self.ridge, self.smooth = int(polish), float(ridge), float(smooth)
        self.mutation, self.wmax, self.sparsity = float(mutation), float(wmax), float(sparsity)
        super().__init__(bank, seed=seed, regions=regions, residual=residual, **shared)  # residual_ridge, fields

    def reset(self) -> None:
        """Start a new stream."""
        super().reset()
        self._pop: np.ndarray | None = None  # (R, N, K) previous final population, best first

    def _after_neutral(self) -> None:
        self._pop = None

    def draw(self, R: int, K: int):
        """The random numbers of one frame: tournament uniforms, crossover factors, mutation steps."""
        G = self.generations
        # one float32 block per frame: numpy's per-call cost dominates, and float32 halves the bits
        block = self.rng.random((R, G, 3 + 2 * K), dtype=np.float32)
        u = block[:, :, :3].astype(np.float64)  # widened exactly: the picks were computed in float64 anyway
        alpha = -0.25 + 1.5 * block[:, :, 3:3 + K]
        # a gene mutates with probability 1/K; the same uniform, rescaled, gives a step of the chosen spread
        v = block[:, :, 3 + K:] * K
        mut = np.where(v < 1.0, (2.0 * v - 1.0) * (np.sqrt(3.0) * self.mutation * self.wmax), 0.0)
        return u, alpha, mut

    def _solve(self, prob: Problem):
        K, R = self.bank.K, self.R
        Q, c, e0 = normal_equations(prob, self.ridge, self.smooth, self.prev, self.sparsity)
        u, alpha, mut = self.draw(R, K)
        hist = np.zeros((R, self.generations + 1))
        carried = self._pop if self.warm != "none" else None
        if carried is None or carried.shape[0] != R:
            carried = np.zeros((R, 1, K))
            n_carried = 0
        else:
            n_carried = carried.shape[1]
        reseed = self.warm != "population" or n_carried == 0
        n_keep = self.elites if self.warm == "elite" else K + 1 + self.elites
        keep = np.empty((R, max(n_keep, 1), K))
        best, best_e = jit.kernels().ga_kernel(Q, c, e0, carried, n_carried, reseed, u, alpha, mut, self.wmax,
                                               self.polish, hist, keep)
        self._pop = keep
        return best, None, {"energy": best_e, "history": hist}
