"""The solver interface: one frame's FP targets in, a bank blend (or a displacement) out.

Every solver answers :meth:`Solver.solve` with a :class:`Solution`: weights over the bank's K
entries, one row per solving region (``(R, K)``; one row when regions are off), plus, for bank-free
solvers, a whole-mesh displacement, and, with the residual step's smooth field, a coefficient per FP
component. Solvers are picked by name (``make_solver("ga", bank)``).

Two options every bank solver shares: ``regions`` (``auto``, ``off``, or a region layout of
:mod:`fapstream.bank.layouts`: ``4`` (= ``on``), ``6``, ``8``, ``learned``) and ``residual`` (``auto``, ``off``,
``bank``, ``full``: the step of :mod:`.residual` after the blend).

Rules shared by every solver (the cases the paper leaves open):

- A frame that asks for nothing (all targets zero, no viseme/expression) gives exactly the neutral face.
- High-level FAPs (FAP 2 expressions at intensity/63, FAP 1 visemes blended by blend/63) select the
  bank's labelled entries. Low-level FAPs transmitted in the same frame are solved on their own
  (components the frame does not transmit are then free) and the two results add, except that a frame
  which moves the jaw or lips with low-level FAPs is shown by those and not by its viseme: they are the
  finer description of the same mouth (the standard lets low-level FAPs override high-level ones), and
  adding both would articulate twice (speech streams carry both, for players that read only one).
- Components a frame does not constrain (the mask) play no part in the fit.
- Feature points that no bank entry moves cannot be fitted; they are left out of the fit.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from ..bank.bank import Bank
from ..errors import ConfigError
from ..face.contact import apply_contact, contact_pairs, hold
from ..mpeg4.motion import FrameTargets, fap_components
from ..util.checks import number
from ..util.text import short_repr


@dataclass
class Solution:
    """The answer for one frame."""

    weights: np.ndarray  # (R, K) float64 bank weights per region (R = 1: one blend for the whole face)
    disp: np.ndarray | None = None  # (V, 3) extra displacement (bank-free solvers), model units
    info: dict = field(default_factory=dict)  # solver diagnostics (fitness, generations, ...)
    coef: np.ndarray | None = None  # (P, 3) residual field coefficients (Solver.field turns them into (V, 3))
    # the frame's rigid pose, from its targets: head (pitch, yaw, roll) and eye (2, 2) rotations in radians,
    # eye thrust (2,) in model units; Solver.positions applies them
    head: np.ndarray = field(default_factory=lambda: np.zeros(3))
    eyes: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    thrust: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass
class Problem:
    """One frame's fit, flattened to the M constrained components.

    ``A`` maps bank weights to the constrained FP components; ``rho`` says how much each component
    belongs to each region.
    """

    A: np.ndarray  # (M, K) float64: FP component motion of each bank entry
    t: np.ndarray  # (M,) float64: target motion of the components, model units
    fp: np.ndarray  # (M,) intp: FP row of each component
    axis: np.ndarray  # (M,) intp: axis (0, 1, 2) of each component
    rho: np.ndarray  # (M, R) float64: region membership of each component (columns sum <= 1 per row)
    mask: np.ndarray  # (P, 3) bool: the constrained components in FP layout
    open_share: np.ndarray | None = None  # (R,) share of each region's FAP components the frame leaves open

    @property
    def M(self) -> int:
        """Number of constrained components."""
        return len(self.t)


ON_WORDS = ("on", "true", "yes")  # regions=on: the quadrants, the bank file's own layout
DEFAULT_LAYOUT = "4"
AUTO_LAYOUT = "6"  # regions=auto on a key-expression bank: the quadrants with the brows apart (measured: README)


def region_layout(bank: Bank, regions: str | bool | int) -> str | None:
    """The region layout a ``regions`` option asks for on ``bank``, or None for one blend of the whole face.

    ``auto``: the quadrants with the brows apart (``6``) on key-expression banks, none on rig banks (measured on
    two faces with the residual step, see the README: ``6`` beats ``4`` on four of six sequences, ``8``,
    ``learned`` and whole-face solving lose; regions lose on a rig's own action units). ``on`` is ``4``, the
    paper's quadrants (and ``auto``'s choice on a face without the brow or eye FPs ``6`` needs); the other names
    are the layouts of :mod:`fapstream.bank.layouts`.
    """
    from ..bank.layouts import layout_names

    if isinstance(regions, bool):
        return DEFAULT_LAYOUT if regions else None
    word = str(regions).lower()
    if word == "auto":
        if bank.meta.get("kind") == "rig":
            return None
        try:
            bank.layout_data(AUTO_LAYOUT)
        except ConfigError:  # a face without the FPs it needs (no brow or eye points): the quadrants always fit
            return DEFAULT_LAYOUT
        return AUTO_LAYOUT
    if word in ("off", "false", "no"):
        return None
    if word in ON_WORDS:
        return DEFAULT_LAYOUT
    if word in layout_names():
        return word
    raise ConfigError(f"regions must be auto, off, on or a layout ({', '.join(layout_names())}), got {regions!r}")


def residual_mode(bank: Bank, residual: str, fields: bool = True) -> str:
    """The residual step a ``residual`` option asks for: ``off``, ``bank`` or ``full``; ``auto`` is ``full`` on
    key-expression banks and ``off`` on rig banks (where the blend already fits to the stream's precision and
    the step changes nothing: measured, see the README). ``fields=False`` is for players whose frames travel
    as bank weights alone (a glTF animation, the live viewer): ``auto`` is then ``bank``, and ``full`` an error."""
    word = str(residual).lower()
    if word == "auto":
        return "off" if bank.meta.get("kind") == "rig" else "full" if fields else "bank"
    if word == "full" and not fields:
        raise ConfigError("residual=full adds a smooth field per frame that bank weights cannot carry (a glTF "
                          "animation, the live viewer); use residual=auto or residual=bank")
    if word in ("off", "bank", "full"):
        return word
    raise ConfigError(f"residual must be auto, off, bank or full, got {residual!r}")


MOUTH_FP_GROUPS = ("2.", "8.")  # FDP groups of the jaw, chin and inner lips, and of the outer lips


def _sends_mouth(targets: FrameTargets) -> bool:
    """Whether the frame transmits low-level FAPs that move the jaw or the lips."""
    if targets.sent is None:
        return False
    rows = [i for i, pid in enumerate(targets.fp_ids) if pid.startswith(MOUTH_FP_GROUPS)]
    return bool(targets.sent[rows].any())


def high_level_weights(bank: Bank, targets: FrameTargets) -> np.ndarray | None:
    """(K,) bank weights the frame's viseme/expression select, or None when it selects none."""
    if not targets.has_high_level:
        return None
    w = np.zeros(bank.K)
    e = targets.expression
    if e is not None:
        for sel, inten in ((e.select1, e.intensity1), (e.select2, e.intensity2)):
            if sel and inten:
                w += bank.select.get(f"expression:{sel}", 0.0) * (inten / 63.0)
    v = targets.viseme
    if v is not None and not _sends_mouth(targets):
        a = v.blend / 63.0
        for sel, share in ((v.select1, a), (v.select2, 1.0 - a)):
            if sel and share:
                w += bank.select.get(f"viseme:{sel}", 0.0) * share
    return w


@dataclass(frozen=True)
class Param:
    """One solver option: a whole number, a number or a choice, within a documented range."""

    kind: type  # int, float or str
    lo: float | None = None
    hi: float | None = None
    choices: tuple = ()

    def parse(self, value, where: str):
        """The checked value; ConfigError naming ``where`` (e.g. ``solver ga: generations``) and what was expected."""
        if self.choices:
            if isinstance(value, bool) and ("on" if value else "off") in self.choices:
                value = "on" if value else "off"  # YAML (a config, a --solver-option value) reads on/off as booleans
            if not any(value == c and type(value) is type(c) for c in self.choices):  # 1 is not True here
                raise ConfigError(f"{where}: expected one of {', '.join(dict.fromkeys(map(str, self.choices)))}, "
                                  f"got {short_repr(value)}")
            return value
        return number(value, self.kind, self.lo, self.hi, where)


RESIDUAL_RIDGE = 5e-4  # the residual step's ridge, relative to the mean diagonal (measured: see the README)


def _region_choices() -> tuple:
    from ..bank.layouts import layout_names

    names = layout_names()
    # a config's YAML reads regions: 4 as a number
    return ("auto", "on", "off", *names, *(int(n) for n in names if n.isdigit()))


REGION_CHOICES = _region_choices()
RESIDUAL_CHOICES = ("auto", "off", "bank", "full")


class Solver(ABC):
    """Base class: holds the bank, the random generator and the per-stream state."""

    name = "base"
    uses_regions = True  # whether the solver honours the regions and residual options
    # the options a solver takes (--solver-option KEY=VALUE), each checked in make_solver before it is built
    params: dict[str, Param] = {"regions": Param(str, choices=REGION_CHOICES),
                                "residual": Param(str, choices=RESIDUAL_CHOICES),
                                "residual_ridge": Param(float, 1e-8, 1e3)}
    # True: solutions carry a whole-mesh displacement (a bank-free solver); players then keep each frame's
    # targets so that :meth:`displacement` can rebuild it wherever the frame is rendered
    adds_displacement = False
    # True (per solver, from its residual option): solutions carry field coefficients (P, 3) that
    # :meth:`field` turns into a displacement; players keep them per frame
    adds_field = False

    def __init__(self, bank: Bank, seed: int = 0, regions: str | bool = "auto", residual: str = "off",
                 residual_ridge: float = RESIDUAL_RIDGE, fields: bool = True):
        if bank.K == 0:
            raise ConfigError(f"bank {bank.name!r} has no entries: there is nothing to blend (build it with recipes, "
                              "or give a mesh folder with expression meshes)")
        layout = region_layout(bank, regions) if self.uses_regions else None
        self.regions = layout is not None
        # the bank as this solver blends it: its regions are the chosen layout's (a view sharing the arrays)
        self.bank = bank = bank.with_layout(layout) if layout is not None else bank
        self.layout = bank.layout  # the layout the (R, K) weights are blended with (R = 1: any)
        self.seed = int(seed)
        self.R = bank.regions.shape[1] if self.regions else 1
        self.movable = self._movable(bank)
        # (R,) how much of each region FAPs can constrain: each FAP component the bank moves, by membership
        comps = fap_components(bank.fp_ids) & self.movable[:, None]
        member = bank.fp_regions if self.regions else np.ones((bank.P, 1))
        self._region_size = comps.sum(axis=1) @ member
        # the face's contact rules, as its rig names them (fapstream.face.contact: the built-in head's lips and lids)
        rules = bank.meta.get("rig_meta", {}).get("contact", ()) if isinstance(bank.meta, dict) else ()
        self._contact = contact_pairs(rules, bank.fp_ids, bank.fapu.as_dict())
        mode = residual_mode(bank, residual, fields) if self.uses_regions else "off"
        self.residual_step = None
        if mode != "off":
            from .residual import Residual

            self.residual_step = Residual(bank, layout, mode, residual_ridge, movable=self.movable,
                                          hold=self.hold_contact)
        self.adds_field = self.residual_step is not None and self.residual_step.adds_field
        self.options: dict = {}  # the checked options it was made with (make_solver fills it in)
        self.reset()

    @staticmethod
    def _movable(bank: Bank) -> np.ndarray:
        """(P,) the FPs some entry moves: FPs no entry moves cannot be fitted by any blend and are left out
        (documented rule)."""
        fpd = bank.fp_disp  # (K, P, 3)
        return np.abs(fpd).max(axis=(0, 2)) > 1e-9 * max(float(np.abs(fpd).max()), 1e-300)

    def reset(self) -> None:
        """Start a new stream: reseed the random generator and forget the previous frame."""
        self.rng = np.random.default_rng(self.seed)
        self.prev: np.ndarray | None = None  # (R, K) previous answer (low-level part)
        if getattr(self, "residual_step", None) is not None:
            self.residual_step.reset()

    def problem(self, targets: FrameTargets, mask: np.ndarray) -> Problem:
        """Flatten the constrained, fittable components of a frame (on a face with contact rules, targets of
        touching parts that would cross meet)."""
        disp = apply_contact(self._contact, self.bank.fp_neutral, targets.disp, mask)
        return self.problem_from(disp, mask)

    def problem_from(self, disp: np.ndarray, mask: np.ndarray) -> Problem:
        """Flatten FP targets disp (P, 3) on the components of mask (P, 3) that the bank can move."""
        m = mask & self.movable[:, None]
        fp, axis = np.nonzero(m)
        A = self.bank.fp_disp[:, fp, axis].T  # (M, K)
        rho = self.bank.fp_regions[fp] if self.regions else np.ones((len(fp), 1))
        open_share = 1.0 - rho.sum(axis=0) / np.maximum(self._region_size, 1e-12)
        return Problem(A, disp[fp, axis], fp, axis, rho, m, np.clip(open_share, 0.0, 1.0))

    def solve(self, targets: FrameTargets) -> Solution:
        """Solve one frame (frames of a stream must come in order: solvers may carry state)."""
        if tuple(targets.fp_ids) != self.bank.fp_ids:
            raise ValueError("targets were made for a different FP list than the bank's "
                             "(build FapToMotion with bank.fp_ids)")
        w_hl = high_level_weights(self.bank, targets)
        mask = targets.mask if w_hl is None else (targets.sent if targets.sent is not None else targets.mask)
        prob = self.problem(targets, mask)
        coef = None
        if prob.M == 0 or not np.any(prob.t):
            low = np.zeros((self.R, self.bank.K))
            disp = None
            info = {"neutral": True}
            self._after_neutral()
            if self.residual_step is not None:
                self.residual_step.reset()  # a neutral frame: the next one starts afresh
            out = low
        else:
            low, disp, info = self._solve(prob)
            low = self.hold_contact(low)
            out = low
            if self.residual_step is not None:
                out, coef = self.residual_step.apply(prob, low)  # holds its corrections before its field
        self.prev = low  # the blend itself: temporal smoothing and warm starts stay within the bounds
        weights = out if w_hl is None else out + w_hl[None, :]
        return Solution(weights, disp, info, coef, targets.head, targets.eyes, targets.thrust)

    def hold_contact(self, weights: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """(R, K) blend weights (or ``base`` plus corrections) held where touching parts would cross
        (:func:`~fapstream.face.contact.hold`)."""
        if not self._contact:
            return weights
        member = self.bank.fp_regions if self.regions else None
        return hold(self._contact, self.bank.fp_neutral, self.bank.fp_disp, member, weights, base)

    def displacement(self, disp: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(V, 3) displacement this solver adds for FP targets disp (P, 3) on mask (P, 3) (``adds_displacement``)."""
        raise NotImplementedError(f"solver {self.name} adds no displacement")

    def prepare(self) -> None:
        """Build the one-off tables the first frame would otherwise build (the residual step's), e.g. before timing."""
        if self.residual_step is not None:
            self.residual_step.prepare()

    def field(self, coef: np.ndarray, dtype=np.float64) -> np.ndarray:
        """(V, 3) displacement of residual field coefficients ``coef`` (P, 3) (``adds_field``)."""
        if self.residual_step is None or not self.residual_step.adds_field:
            raise NotImplementedError(f"solver {self.name} adds no residual field (residual=full gives one)")
        return self.residual_step.field(coef, dtype)

    def _after_neutral(self) -> None:  # noqa: B027 - an optional hook, empty unless a solver keeps state
        """Hook: a frame was answered with the neutral face (no search ran)."""

    @abstractmethod
    def _solve(self, prob: Problem) -> tuple[np.ndarray, np.ndarray | None, dict]:
        """Solve a non-trivial problem: (R, K) weights, optional (V, 3) displacement, info."""

    def positions(self, sol: Solution, dtype=np.float64) -> np.ndarray:
        """(V, 3) vertex positions of a solution: the blend, any displacement or residual field, and the frame's
        head and eye pose (:func:`~fapstream.bank.posed.frame_positions`, as players and exports build it)."""
        from ..bank.posed import frame_positions

        extra = None
        if sol.disp is not None:
            extra = np.asarray(sol.disp, dtype)
        if sol.coef is not None:
            field_ = self.field(sol.coef, dtype)
            extra = field_ if extra is None else extra + field_
        return frame_positions(self.bank, sol.weights, sol.head, sol.eyes, sol.thrust, extra, dtype)


SOLVERS: dict[str, type[Solver]] = {}
SOLVER_MODULES = ("ga", "ga_paper", "lsq", "rbf")


def register(cls: type[Solver]) -> type[Solver]:
    """Class decorator: make a solver available by its ``name``."""
    SOLVERS[cls.name] = cls
    return cls


def solver_names() -> list[str]:
    """Names of every solver (importing their modules registers them)."""
    import importlib

    for module in SOLVER_MODULES:  # importing a solver's module registers it (sys.modules makes repeats free)
        importlib.import_module(f"{__package__}.{module}")
    return sorted(SOLVERS)


def check_solver_options(name: str, options: dict) -> dict:
    """The options checked against the solver's declared :attr:`Solver.params`; ConfigError naming the option."""
    if name not in solver_names():
        raise ConfigError(f"unknown solver {name!r} (expected one of {', '.join(sorted(SOLVERS))})")
    params = SOLVERS[name].params
    out = {}
    for key, value in options.items():
        if key not in params:
            raise ConfigError(f"solver {name}: unknown option {key!r} (expected one of {', '.join(sorted(params))})")
        out[key] = params[key].parse(value, f"solver {name}: {key}")
    return out


def make_solver(name: str, bank: Bank, seed: int = 0, fields: bool = True, **options) -> Solver:
    """A solver by name (``ga``, ``ga-paper``, ``nnls``, ``rbf``) with its options (checked first); ``fields=False``
    for a player whose frames are bank weights alone (:func:`residual_mode`)."""
    checked = check_solver_options(name, options)  # first: it imports the solver modules, which register them
    solver = SOLVERS[name](bank, seed=seed, fields=fields, **checked)
    solver.options = dict(checked)
    return solver
