"""``rbf``: the bank-free geometric baseline (Noh et al. 2000): the FP displacements are spread over
the mesh by a thin-plate-spline radial basis function, one per axis, fitted on the FPs whose
component the frame constrains. Eyeballs stay rigid. This is what the paper argues against: it
knows nothing of cheeks or folds (and from FAP-only components it is often worse than nothing).
"""

from __future__ import annotations

import numpy as np

from .base import Param, Problem, Solver, register


@register
class RBFSolver(Solver):
    """Thin-plate-spline interpolation of the FP displacements over the whole mesh, per axis."""

    name = "rbf"
    params = {"kernel": Param(str, choices=("thin_plate_spline", "linear", "cubic", "quintic")),
              "smoothing": Param(float, 0.0, 1e6)}
    uses_regions = False
    adds_displacement = True

    def __init__(self, bank, seed: int = 0, regions="off", kernel: str = "thin_plate_spline", smoothing: float = 0.0,
                 fields: bool = True):
        self.kernel, self.smoothing = kernel, float(smoothing)
        self._maps: dict[bytes, list[np.ndarray]] = {}
        super().__init__(bank, seed=seed, regions="off")
        moving = np.ones(bank.V, bool)
        for idx in bank.eye_vertices.values():
            moving[idx] = False
        self._moving = np.flatnonzero(moving)

    def _operator(self, fps: np.ndarray) -> np.ndarray:
        """(V', n) linear map from n FP values to the moving vertices (cached per FP set)."""
        from scipy.interpolate import RBFInterpolator  # here, not at import: listing the solvers must stay cheap

        key = fps.tobytes()
        op = self._maps.get(key)
        if op is None:
            x = self.bank.fp_neutral[fps]
            n = len(fps)
            try:
                if n < 5:  # too few points for the spline's affine part
                    raise np.linalg.LinAlgError
                interp = RBFInterpolator(x, np.eye(n), kernel=self.kernel, smoothing=self.smoothing, degree=1)
            except np.linalg.LinAlgError:  # few or coplanar FPs: a plain linear-kernel interpolant
                interp = RBFInterpolator(x, np.eye(n), kernel="linear", smoothing=self.smoothing, degree=0)
            op = interp(self.bank.neutral[self._moving])
            self._maps[key] = op
        return op

    def _solve(self, prob: Problem):
        disp = np.zeros((self.bank.V, 3))
        for axis in range(3):
            sel = prob.axis == axis
            if not sel.any():
                continue
            op = self._operator(prob.fp[sel])
            disp[self._moving, axis] = op @ prob.t[sel]
        return np.zeros((1, self.bank.K)), disp, {}

    def displacement(self, disp: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(V, 3) spline displacement for FP targets disp (P, 3) on the components of mask (P, 3)."""
        prob = self.problem_from(np.asarray(disp, float), np.asarray(mask, bool))
        if prob.M == 0:
            return np.zeros((self.bank.V, 3))
        return self._solve(prob)[1]
