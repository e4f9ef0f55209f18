"""The paper's GA done literally, on whole meshes: slow, kept as the reference the fast weight-space
solver (``ga-paper``) is checked against, and as the "literal" column of the solver benchmark."""

from __future__ import annotations

import numpy as np

from ..bank.bank import Bank
from . import jit
from .base import Problem
from .ga_paper import subgoals


def literal_paper_ga(bank: Bank, prob: Problem, u: np.ndarray, movable: np.ndarray, R: int,
                     wcap: float = 2.0) -> np.ndarray:
    """(V, 3) displacement the paper's GA finds, averaging and rescaling whole meshes.

    ``u`` (R, G, 3) are the tournament uniforms (the same draws the fast solver uses). The weight
    cap is applied through the mesh's known blend weights, exactly as in the fast solver.
    """
    kern = jit.kernels()
    T, tnorm, valid, insub, tlen = subgoals(prob, bank.P, R, movable)
    maskf = prob.mask.astype(float)
    answers = []
    for r in range(R):
        # each individual: a whole displacement mesh (V, 3) and the bank weights it is made of
        motion = [(np.linalg.norm(bank.fp_disp[k] * maskf, axis=1) * insub[r]).sum() for k in range(bank.K)]
        motion = np.array(motion)
        members = [k for k in range(bank.K) if motion[k] > 1e-6 * max(motion.max(), 1e-300)]
        meshes = [bank.disp[k].astype(np.float64) for k in members]
        weights = [np.eye(bank.K)[k] for k in members]

        def fitness(mesh, r=r):
            # the same scalar cosine mean as the fast solver, so ties break identically
            return kern.fitness(np.ascontiguousarray(mesh[bank.fp_vertex] * maskf), T, tnorm, valid[r])

        if tlen[r] <= 0 or not meshes:
            answers.append(np.zeros((bank.V, 3)))
            continue
        fit = [fitness(m) for m in meshes]
        b = int(np.argmax(fit))  # the first best member, as a scan in order finds it
        best_mesh, best_fit = meshes[b], fit[b]
        n = len(meshes)
        if n >= 3:
            for g in range(u.shape[1]):
                i, j, k = kern.pick3(u[r, g], n)
                worst, pa, pb = i, j, k
                if fit[pa] < fit[worst]:
                    worst, pa = pa, worst
                if fit[pb] < fit[worst]:
                    worst, pb = pb, worst
                child = 0.5 * (meshes[pa] + meshes[pb])
                cw = 0.5 * (weights[pa] + weights[pb])
                F = child[bank.fp_vertex] * maskf
                length = kern.length_sum(np.ascontiguousarray(F), insub[r])
                if length > 1e-12 * tlen[r]:
                    s = tlen[r] / length
                    if cw.max() > 0 and s * cw.max() > wcap:
                        s = wcap / cw.max()
                    meshes[worst], weights[worst] = s * child, s * cw
                    fit[worst] = fitness(meshes[worst])
                    if fit[worst] > best_fit:
                        best_fit, best_mesh = fit[worst], meshes[worst]
        answers.append(best_mesh)
    if R == 1:
        return answers[0]
    return np.einsum("vr,rvc->vc", bank.regions, np.stack(answers))
