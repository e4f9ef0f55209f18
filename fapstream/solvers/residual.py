"""The residual step: after the bounded blend, spread the FP error that remains over the mesh, in two parts.

1. **Bank-span correction** (``residual=bank``): per region r, the ridge regression from FP motion to vertex
   motion fitted on the bank entries. Its answer is a signed correction of the region's weights,

       a_r = argmin_a  sum_c fit[c, r] (A[c] a - e_r[c])^2 + sum_u fit[u, r] (A[u] a)^2
                       + lam s |a|^2 + mu s |D_r a|^2,            e_r = t - A w_r  (the blend's error)

   over the components c the frame constrains; u are the components a FAP could move but the stream leaves
   free (they stay where the blend puts them), D_r a the vertex motion the correction makes over the region's
   skin, s the mean diagonal of the region's normal matrix (``mu`` = MESH, 0.008). ``lam`` is chosen per frame
   and region from a ladder (:data:`RIDGE_LADDER` times ``residual_ridge``, 0.5 down to 1e-6) by generalised
   cross-validation, RSS / (n - tr(A G))^4 over the region's n observed components, with a soft penalty on
   corrections beyond ~3 in weight; the ladder's answers are blended by that score (so the choice is continuous
   in the targets). A single ridge is either too strong for the cancelling combinations a one-sided unit needs
   on a key-expression bank (the brows, a mouth corner) or too weak where the FPs do not pin the entries (units
   outside the bank's span), which amplifies the FAP rounding. The surface still moves only as combinations of
   the bank's own entries, but no longer only in [0, wmax]: a key-expression bank reaches unit combinations none
   of its entries holds (by the dual form of the ridge, a regression from FP motion to vertex motion fitted on
   the entries answers exactly such a combination). The fit windows are the layout's weights with a wider seam
   (:attr:`~fapstream.bank.layouts.LayoutData.fit`), so each region sees enough components. Then the change
   from the previous frame in the directions the frame's FPs do not observe ((I - G A) applied to it) is taken
   back by :data:`STEADY`: those directions jitter with the bounded blend's active set and no FP sees them.
   It travels as weights: the solution stays (R, K). On a face with contact rules the corrections are then held
   at contact (:func:`fapstream.face.contact.hold`: on the lids they may close only what the blend leaves open).
2. **Smooth field** (``residual=full``): what is still left at the FPs is interpolated by a Gaussian kernel
   of width ``0.3 ES0``, per axis, in a space where the upper and lower lips lie apart (a fourth coordinate,
   +-``0.5 ES0``, from the geodesic distances to the upper and lower lip FPs), held at 0 on the unsaid
   components and restricted to the vertices the bank moves (not the eyeballs). It travels as a per-frame
   coefficient vector (P, 3), one number per FP component (:attr:`Solution.coef`); :meth:`Residual.field`
   turns it into the (V, 3) displacement (a fixed (P, V') kernel: a glTF exporter would carry its rows, one
   morph target per FP component, weighted by the coefficients).

Both parts first remove what FAP rounding explains: a region whose blend error is, in RMS, no more than half
a FAPU step is left as it is, and otherwise each component's error is shrunk towards 0 by half its step (soft
threshold), so a blend that already fits to within the stream's precision (a rig bank) is left exactly as it
was. A region none of whose own components asks for motion stays neutral, as the solvers' rule has it.
Corrections are capped (|a| <= ``AMAX``) and the field's kernel system is regularised, so nothing explodes on
a localised bank. Everything a frame's mask decides (the per-region regressions, the kernel system) is
computed once per mask and cached: a frame then costs a few small matrix products (a few hundred
microseconds; ``scripts/bench_solvers.py``). The step keeps one frame of state (the steadying), reset with
the solver and after a neutral frame.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from ..bank.layouts import LOWER_LIP, UPPER_LIP  # the lip FPs the field's fourth coordinate keeps apart
from ..mpeg4.motion import FapToMotion

MODES = ("off", "bank", "full")
AMAX = 8.0  # cap on a bank-span weight correction (a safety net; GCV_SOFTCAP keeps corrections far below it)
FIELD_WIDTH = 0.3  # Gaussian kernel width, in ES0
FIELD_RIDGE = 0.1  # kernel system regularisation (kernel values are <= 1)
LIP_GAP = 0.5  # how far apart the lips are put in the kernel's fourth coordinate, in ES0
LIP_SEAM = 0.15  # over what geodesic distance difference the lip coordinate changes sign, in ES0
GATE = 1.0  # soft threshold, in half FAPU steps (1.0: what rounding to whole units explains)
UNSAID = 1.0  # weight of keeping an unsaid component (one the stream's FAPs leave free) where the blend has it
MESH = 0.008  # weight (relative, like the ridge) of the vertex motion a correction makes over its region
# the ridge is chosen per frame and region from a ladder (multiples of ``residual_ridge``) by generalised
# cross-validation: the ridge that shrinks cancelling combinations of entries (the ones a one-sided unit on a
# key-expression bank needs) is too strong where the FPs pin them, and too weak where they do not. The heavy
# rungs (10-1000) leave a unit outside the bank's span (a lip roll on ICT-FaceKit) to the smooth field instead
# of a cancelling combination that moves the jaw; they were added on five seeds of each evaluation sequence
# (``fapplay eval --seed-check 0,1,2,3,4``), not on the evaluation's own seed alone
RIDGE_LADDER = (1000.0, 100.0, 10.0, 1.0, 0.1, 0.01, 0.002)
GCV_POWER = 4.0  # score = RSS / (n - dof) ** GCV_POWER (2 is plain GCV; higher favours fewer degrees of freedom)
GCV_SHARPNESS = 4.0  # the ladder's corrections are blended with weights score ** -GCV_SHARPNESS (continuous in t)
GCV_SOFTCAP = 3.0  # a correction with weights beyond ~this is implausible: its score grows as exp((max|a| / cap)^4)
GCV_COUNT = 1e-3  # components whose fit window weight is above this count as observations of a region
# per frame, this share of the change in the directions the frame's FPs do not observe (the weights' null space
# under the chosen regression) is taken back towards the previous frame: those directions jitter with the bounded
# blend's active set, and no FP sees them either way
STEADY = 0.25
CACHED_MASKS = 16


def fapu_steps(bank) -> np.ndarray:
    """(P, 3) model-unit step of one FAP unit on each FP component a linear FAP moves (0 where none does)."""
    q = np.zeros((bank.P, 3))
    for _, p, axis, scale in FapToMotion(bank.fp_ids, bank.fapu).components:
        q[p, axis] = max(q[p, axis], abs(scale))
    return q


def within_rounding(e: np.ndarray, th: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(R,) whether each row of errors e (R, M), weighted by ``weight`` (R, M), is no larger (RMS) than what
    rounding by the half steps th (M,) explains."""
    return (weight * e * e).sum(axis=1) <= (weight * th * th).sum(axis=1)


def soft_threshold(e: np.ndarray, th: np.ndarray) -> np.ndarray:
    """e shrunk towards 0 by th, elementwise (0 inside +-th)."""
    return np.sign(e) * np.maximum(np.abs(e) - th, 0.0)


class Residual:
    """The residual step of one solver, on its bank (view) and layout; ``mode`` is ``bank`` or ``full``."""

    def __init__(self, bank, layout: str | None, mode: str, ridge: float, movable: np.ndarray | None = None,
                 hold=None):
        if mode not in MODES[1:]:
            raise ValueError(f"residual mode must be bank or full, got {mode!r}")
        self.bank, self.mode, self.ridge = bank, mode, float(ridge)
        self.hold = hold  # (weights, base) -> weights: the face's contact rules on the corrections (None: none)
        # FP components a FAP could move but the stream leaves unsaid: the correction keeps them where the blend is
        movable = np.ones(bank.P, bool) if movable is None else np.asarray(movable, bool)
        self.sayable = (fapu_steps(bank) > 0) & movable[:, None]  # (P, 3)
        if layout is None:  # whole face: one region, every component in it
            self.fit = np.ones((bank.P, 1))
            self.blend = np.ones((bank.P, 1))
        else:
            self.fit = bank.layout_data(layout).fit  # (P, R)
            self.blend = bank.fp_regions  # (P, R) the layout the weights are blended with
        self.steps = 0.5 * GATE * fapu_steps(bank)  # (P, 3) soft threshold per component
        self._masks: OrderedDict = OrderedDict()
        self.prev: np.ndarray | None = None  # (R, K) the previous frame's weights (reset per stream)
        self._kernel: np.ndarray | None = None  # (V', P) field kernel, built on first use
        self._field_vertices: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous frame (a new stream, or after a neutral frame)."""
        self.prev = None

    @property
    def adds_field(self) -> bool:
        """Whether solutions carry field coefficients."""
        return self.mode == "full"

    def prepare(self) -> None:
        """Build now what the first frame would otherwise build: the mesh Gram matrices and the field's kernel."""
        self._mesh_gram()
        if self.adds_field:
            self._field_kernel()

    # -- per mask --------------------------------------------------------------------------------------
    def _for_mask(self, prob):
        """(R, K, M) bank-span regressions and the (M, M) inverse kernel system of a problem's mask (cached)."""
        key = prob.mask.tobytes()
        hit = self._masks.get(key)
        if hit is not None:
            self._masks.move_to_end(key)
            return hit
        A = prob.A  # (M, K)
        K = A.shape[1]
        fit = self.fit[prob.fp]  # (M, R)
        ufp, uax = np.nonzero(self.sayable & ~prob.mask)  # unsaid components: held where the blend puts them
        Au = self.bank.fp_disp[:, ufp, uax].T  # (U, K)
        fit_u = self.fit[ufp]
        L, R = len(RIDGE_LADDER), fit.shape[1]
        G = np.zeros((L, R, K, len(prob.t)))  # per ridge of the ladder and region: error -> weight correction
        dof = np.zeros((L, R))  # their degrees of freedom, tr(A G)
        for r in range(R):
            if not fit[:, r].any():
                continue  # the region constrains nothing: no correction
            Q = A.T @ (fit[:, r, None] * A)
            scale = float(np.mean(np.diag(Q)))
            if scale <= 1e-300:
                continue
            Q += UNSAID * (Au.T @ (fit_u[:, r, None] * Au))
            if MESH:
                Q += MESH * scale * self._mesh_gram()[r]
            for i, step in enumerate(RIDGE_LADDER):
                G[i, r] = np.linalg.solve(Q + step * self.ridge * scale * np.eye(K), A.T * fit[:, r][None])
                dof[i, r] = np.trace(A @ G[i, r])
        count = (fit > GCV_COUNT).sum(axis=0).astype(np.float64)  # (R,) observations per region
        Kinv = None
        if self.adds_field:
            # the field interpolates the error at the said components and 0 at the unsaid ones
            fp = np.concatenate([prob.fp, ufp])
            axis = np.concatenate([prob.axis, uax])
            f = self._features()[self.bank.fp_vertex[fp]]  # (M + U, 4)
            same = axis[:, None] == axis[None, :]
            Kg = np.exp(-((f[:, None] - f[None]) ** 2).sum(-1) / (2 * self._width() ** 2)) * same
            weight = np.concatenate([np.ones(len(prob.t)), np.full(len(ufp), UNSAID)])
            Kinv = np.linalg.inv(Kg + FIELD_RIDGE * np.diag(1.0 / weight))[:, :len(prob.t)]  # (M + U, M)
            Kinv = (Kinv, fp, axis)
        seen = G @ A  # (L, R, K, K) each regression's projection on the directions the frame's FPs observe
        hit = (G, Kinv, self.blend[prob.fp], self.steps[prob.fp, prob.axis], fit, np.maximum(count - dof, 1e-9), seen)
        self._masks[key] = hit
        if len(self._masks) > CACHED_MASKS:
            self._masks.popitem(last=False)
        return hit

    def _mesh_gram(self) -> np.ndarray:
        """(R, K, K) per region, the squared vertex motion of a weight correction over the skin (weighted by the
        region's blend weights), normalised to a mean diagonal of 1."""
        if getattr(self, "_gram", None) is None:
            bank = self.bank
            skin = bank.skin_vertices if bank.skin_vertices is not None else np.arange(bank.V)
            D = np.asarray(bank.disp[:, skin], np.float64).reshape(bank.K, -1)  # (K, 3S)
            rho = bank.regions[skin].astype(np.float64) if self.blend.shape[1] > 1 else np.ones((len(skin), 1))
            gram = np.stack([(D * np.repeat(rho[:, r], 3)[None]) @ D.T for r in range(rho.shape[1])])
            scale = np.maximum(np.einsum("rkk->r", gram) / bank.K, 1e-300)
            self._gram = gram / scale[:, None, None]
        return self._gram

    # -- per frame -------------------------------------------------------------------------------------
    def apply(self, prob, low: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Weights (R, K) = the blend ``low`` (R, K) plus its bank-span correction, and the field coefficients
        (P, 3) (None unless ``full``) for a non-trivial problem."""
        G, Kinv, blend, th, fit, free, seen = self._for_mask(prob)
        A, t = prob.A, prob.t
        raw = t[None, :] - low @ A.T  # (R, M): each region's blend error
        e = soft_threshold(raw, th[None, :])
        ladder = np.einsum("lrkm,rm->lrk", G, e)  # (L, R, K) the correction each ridge gives
        rss = np.einsum("lrm,mr->lr", (e[None] - ladder @ A.T) ** 2, fit)  # (L, R) what each leaves
        # generalised cross-validation per region, the implausibly large corrections penalised, and the ladder
        # blended by score (a continuous choice: no switching between frames)
        score = np.log(np.maximum(rss, 1e-300)) - GCV_POWER * np.log(free)
        score += (np.abs(ladder).max(axis=2) / GCV_SOFTCAP) ** 4
        p = np.exp(-GCV_SHARPNESS * (score - score.min(axis=0)))
        p /= p.sum(axis=0)
        a = np.clip(np.einsum("lr,lrk->rk", p, ladder), -AMAX, AMAX)
        # a region none of whose own components asks for motion stays neutral (the solvers' rule), whatever its
        # wider fit window sees; one whose blend fits to within the stream's precision is left as it is
        asks = ((blend > 0) & (t != 0)[:, None]).any(axis=0)
        still = ~asks | within_rounding(raw, th, fit.T)  # (R,)
        a[still] = 0.0
        w = low + a
        if STEADY and self.prev is not None and self.prev.shape == w.shape:
            d = w - self.prev
            observed = np.einsum("lr,lrkj,rj->rk", p, seen, d)  # the part of the change the FPs see
            w -= STEADY * (d - observed) * ~still[:, None]
        self.prev = w.copy()
        if self.hold is not None:
            w = self.hold(w, low)
        if Kinv is None:
            return w, None
        pred = np.einsum("mr,rm->m", blend, w @ A.T) if w.shape[0] > 1 else A @ w[0]
        left = t - pred
        if within_rounding(left[None], th, np.ones((1, len(t))))[0]:
            return w, None
        Kinv, fp, axis = Kinv
        coef = np.zeros((self.bank.P, 3))
        coef[fp, axis] = Kinv @ soft_threshold(left, th)
        return w, coef

    # -- the field -------------------------------------------------------------------------------------
    def _width(self) -> float:
        return FIELD_WIDTH * self.bank.fapu.ES0

    def _features(self) -> np.ndarray:
        """(V, 4): position and the lip coordinate (negative on the upper lip side, positive on the lower)."""
        cached = self.bank.__dict__.get("_residual_features")
        if cached is not None:
            return cached
        from ..bank.layouts import geodesic_distances

        row = {p: i for i, p in enumerate(self.bank.fp_ids)}
        up = [int(self.bank.fp_vertex[row[p]]) for p in UPPER_LIP if p in row]
        lo = [int(self.bank.fp_vertex[row[p]]) for p in LOWER_LIP if p in row]
        es0 = self.bank.fapu.ES0
        lip = np.zeros(self.bank.V)
        if up and lo:
            d = geodesic_distances(self.bank, [up, lo])
            with np.errstate(invalid="ignore"):
                lip = np.nan_to_num(np.clip((d[:, 0] - d[:, 1]) / (LIP_SEAM * es0), -1.0, 1.0))
        feats = np.hstack([self.bank.neutral, (LIP_GAP * es0 * lip)[:, None]])
        self.bank.__dict__["_residual_features"] = feats
        return feats

    def field_vertices(self) -> np.ndarray:
        """Indices of the vertices the field moves: those some bank entry moves, eyeballs excepted."""
        if self._field_vertices is None:
            moves = np.abs(self.bank.disp).max(axis=(0, 2)) > 0
            for idx in self.bank.eye_vertices.values():
                moves[np.asarray(idx)] = False
            self._field_vertices = np.flatnonzero(moves)
        return self._field_vertices

    def field_basis(self, fp: np.ndarray, axis: np.ndarray) -> np.ndarray:
        """(n, V, 3) float32 displacement of a unit coefficient on each FP component (fp[i], axis[i]): the morph
        targets a glTF exporter would add, weighted per frame by ``coef[fp, axis]``."""
        kernel = self._field_kernel()
        out = np.zeros((len(fp), self.bank.V, 3), np.float32)
        for i, (p, a) in enumerate(zip(np.asarray(fp), np.asarray(axis), strict=True)):
            out[i, self.field_vertices(), a] = kernel[p]
        return out

    def field(self, coef: np.ndarray, dtype=np.float64) -> np.ndarray:
        """(V, 3) displacement of field coefficients ``coef`` (P, 3)."""
        out = np.zeros((self.bank.V, 3), dtype)
        coef = np.asarray(coef)
        if not coef.any():
            return out
        out[self.field_vertices()] = (coef.astype(np.float32).T @ self._field_kernel()).T
        return out

    def _field_kernel(self) -> np.ndarray:
        """(P, V') float32 kernel between the FPs and the field's vertices (built on first use)."""
        if self._kernel is None:
            f = self._features()
            fv = f[self.field_vertices()]
            fp = f[self.bank.fp_vertex]
            d2 = (fp ** 2).sum(1)[:, None] - 2 * fp @ fv.T + (fv ** 2).sum(1)[None]
            self._kernel = np.exp(-np.maximum(d2, 0.0) / (2 * self._width() ** 2)).astype(np.float32)  # (P, V')
        return self._kernel
