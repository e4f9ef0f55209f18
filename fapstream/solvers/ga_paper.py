"""``ga-paper``: the genetic algorithm of Zhu & Lee, exactly, held in weight space.

The population starts as the bank's key expressions. Each generation picks three distinct
individuals at random; fitness is the mean over the region's feature points of cos(angle) between
the target FP motion and the individual's; the worst of the three is replaced by the average of the
other two, rescaled so the sum of its FP motion lengths equals the target's. After the generations,
the answer is the best individual ever seen. Each of the four regions runs on its own sub-goal (the
FPs of that region); the region answers are blended with the bank's soft region weights.

Every individual is a linear combination of bank entries and averaging and scaling are linear, so
an individual is held as a weight vector (K,) with its FP motion (P, 3); this is the same algorithm
as averaging whole meshes (``fapstream.solvers.reference`` does it literally; a test shows the two
agree), at a fraction of the cost. The kernel is compiled with numba (or runs as its numpy mirror,
see :mod:`fapstream.solvers.jit`).

Decisions where the paper is silent:

- An FP whose target is the zero vector has no angle: it is left out of the cosine mean (but its
  length, zero, still counts in the length sum).
- Components the frame does not constrain are left out of both vectors.
- A region whose sub-goal has no constrained FP, or only zero targets, answers the neutral face.
- Bank members that do not move a region's FPs (a left-eye blink seen from the right-cheek
  region) are left out of that region's population, and a rescale may not push any weight above
  ``wcap``: without these guards the rescale divides by ~0 and explodes (measured on ICT-FaceKit).
- An offspring whose FP motion is all but zero cannot be rescaled and is discarded.
"""

from __future__ import annotations

import numpy as np

from . import jit
from .base import Param, Problem, Solver, register

MEMBERSHIP = 0.2  # an FP belongs to a region's sub-goal where its region weight exceeds this


def subgoals(prob: Problem, P: int, R: int, movable: np.ndarray):
    """Per-region FP sets of a problem: masked target (P, 3), its norms, valid and sub-goal FPs (R, P)."""
    T = np.zeros((P, 3))
    T[prob.fp, prob.axis] = prob.t
    tnorm = np.linalg.norm(T, axis=1)
    constrained = prob.mask.any(axis=1) & movable
    member = np.zeros((P, R))
    member[prob.fp] = prob.rho  # rows of one FP repeat the same weights
    insub = np.ascontiguousarray(((member > MEMBERSHIP) & constrained[:, None]).T, np.float64)  # (R, P)
    valid = insub * (tnorm > 0)[None, :]
    tlen = (insub * tnorm[None, :]).sum(axis=1)
    return T, tnorm, valid, insub, tlen


@register
class PaperGASolver(Solver):
    """The paper's GA (population = the bank, 3-way tournament, average + length rescale, 70 generations)."""

    name = "ga-paper"
    params = {**Solver.params, "generations": Param(int, 1, 10_000),
              "warm": Param(str, choices=("none", "population")), "wcap": Param(float, 1e-6, 100.0)}

    def __init__(self, bank, seed: int = 0, regions="on", generations: int = 70, warm: str = "none",
                 wcap: float = 2.0, residual: str = "off", **shared):
        if warm not in ("none", "population"):
            raise ValueError(f"warm must be none or population, got {warm!r}")
        self.generations = int(generations)
        self.warm = warm
        self.wcap = float(wcap)
        super().__init__(bank, seed=seed, regions=regions, residual=residual, **shared)  # residual_ridge, fields

    def reset(self) -> None:
        """Start a new stream."""
        super().reset()
        self._pop: np.ndarray | None = None  # (R, N, K) final population of the previous frame

    def _after_neutral(self) -> None:
        self._pop = None

    def draw(self, R: int) -> np.ndarray:
        """The random numbers of one frame: (R, G, 3) uniforms for the tournament picks."""
        return self.rng.random((R, self.generations, 3))

    def populations(self, prob: Problem, insub: np.ndarray):
        """Initial populations per region: bank members that move the region (or the warm population)."""
        bank = self.bank
        K, P, R = bank.K, bank.P, self.R
        fpm = bank.fp_disp * prob.mask[None]  # (K, P, 3) masked
        if self.warm == "population" and self._pop is not None and self._pop.shape == (R, K, K):
            W = self._pop.copy()
            F = (W.reshape(R * K, K) @ fpm.reshape(K, -1)).reshape(R, K, P, 3)
            return W, F, self._sizes.copy()
        W = np.zeros((R, K, K))
        F = np.zeros((R, K, P, 3))
        sizes = np.zeros(R, np.int64)
        motion = insub @ np.linalg.norm(fpm, axis=2).T  # (R, K): each member's FP motion in each sub-goal
        for r in range(R):
            members = np.flatnonzero(motion[r] > 1e-6 * max(motion[r].max(), 1e-300))
            n = len(members)
            W[r, np.arange(n), members] = 1.0
            F[r, :n] = fpm[members]
            sizes[r] = n
        return W, F, sizes

    def _solve(self, prob: Problem):
        bank = self.bank
        T, tnorm, valid, insub, tlen = subgoals(prob, bank.P, self.R, self.movable)
        W, F, sizes = self.populations(prob, insub)
        u = self.draw(self.R)
        hist = np.zeros((self.R, self.generations + 1))
        best, best_fit = jit.kernels().paper_ga_kernel(W, F, sizes, T, tnorm, valid, insub, tlen, u, self.wcap, hist)
        best[tlen <= 0] = 0.0  # a region with nothing to match stays neutral
        self._pop, self._sizes = W, sizes
        return best, None, {"fitness": best_fit, "history": hist}
