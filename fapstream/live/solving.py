"""One frame at a time: FAP frame -> the player's solver (warm-started) -> the message a viewer gets.

Message formats (JSON text, one message per WebSocket frame):

- ``hello`` (first message on ``/ws``): ``{"type": "hello", "bank", "labels": [K], "regions": [R], "layout"
  (the region layout's name, :mod:`fapstream.bank.layouts`; null for one whole-face blend), "targets": [[k, r],
  ...]`` (for each morph target of ``/bank.glb`` in order: its entry and region row, ``r = -1`` for a whole-entry
  target), ``"target_names", "joints": [names], "fps"}``;
- ``frame``: ``{"type": "frame", "frame": n (the server's count from 0), "t": seconds, "source_frame":
  the sender's frame number, "weights": [R][K] (rounded to 1e-4), "head": [pitch, yaw, roll] radians,
  "eyes": [[yaw, pitch] left, right] radians, "thrust": [left, right] model units, "joints": {name:
  [x, y, z, w]} (the skin's rotations: what the viewer sets on the bones), "translations": {name: [x, y,
  z]} (eye joints, when the eyes thrust), "latency_ms": arrival to message}``.

**An avatar bank** (built from a glTF or VRM file: ``/bank.glb`` is that file itself, :class:`AvatarPoser`): the
hello's ``targets``, ``target_names`` and ``joints`` are empty and it carries ``"avatar": {"file", "meshes": {glTF
mesh index: [for each of its morph targets, in order: [[k, w], ...] (its weight is the sum of w times entry k's
weight, the one row of ``weights``)]}, "nodes": [glTF node indices the frames turn], "to_rig": [16] (row-major: the
file's world turned into the rig's axes, the face looking +z, y up), "frame": [[x, y, z], ...] (the points to
frame, rig axes: the convex hull of what follows the head, as fapstream's renderer frames it)}``; a frame carries
``"nodes": {node index: [x, y, z, w]}`` (local rotations) and ``"node_translations": {node index: [x, y, z]}``
(local translations, only where a node leaves its rest place) instead of ``joints`` and ``translations``.

**ARKit-52 weights** (:class:`ArkitFeed`, for viewers that ask, ``/ws?weights=arkit``): their hello also carries
``"arkit": {"names": [the 52 ARKit names, Live Link's order], "source": how they are made, "missing": [names sent as
0: the bank has no entry]}``, and each frame ``"arkit": {"weights": {name: weight 0..1 (rounded to 1e-4)}, "head":
[yaw, pitch, roll], "eyes": [[yaw, pitch, roll] left, right]}`` (Live Link Face's radians and signs: a
``weights.json`` frame's fields, :mod:`fapstream.bank.arkit`).
"""
from __future__ import annotations

import os

import numpy as np

from ..arkit import ARKIT_NAMES
from ..bank.arkit import FITTED_BANK, arkit_weights, is_arkit, livelink_angles, missing_shapes
from ..bank.bank import Bank
from ..errors import ConfigError
from ..gltf.avatar import AvatarPoser, avatar_meta
from ..gltf.skin import skeleton
from ..gltf.targets import SPLIT, WHOLE, target_layout
from ..mpeg4.fapfile import FapFrame
from ..mpeg4.faps import N_FAPS
from ..mpeg4.motion import FapToMotion
from ..solvers.base import Solver

WEIGHT_DECIMALS = 4  # weights are sent rounded to 1e-4
POSE_DECIMALS = 6  # angles, quaternions and offsets


class LiveSolver:
    """Solves frames in arrival order with one warm-started solver, and says what viewers need to know."""

    def __init__(self, bank: Bank, solver: Solver, masked: str = "zero", used=None, fps: float = 25.0):
        if solver.adds_displacement or solver.adds_field:
            what = f"the {solver.name} solver" if solver.adds_displacement else "residual=full"
            raise ConfigError(f"{what} adds a displacement field per frame, which the viewer's morph targets cannot "
                              "show; choose a bank solver (ga, ga-paper, nnls) with residual=auto or bank")
        self.bank = solver.bank  # the bank with the solver's region layout: the targets the weights play on
        self.solver = solver
        self.fps = float(fps)
        self.masked, self.used = masked, used
        # a file's FAP set is known before it plays; a live stream learns it as frames arrive
        self.learning = used is None
        self.conv = FapToMotion(bank.fp_ids, bank.fapu, masked=masked, used=() if used is None else used)
        self.layout = target_layout(self.bank, SPLIT if solver.R > 1 else WHOLE)
        # an avatar bank's viewers load the avatar file itself: its own targets and bones (checked to be the bank's)
        self.avatar = AvatarPoser(self.bank) if avatar_meta(self.bank) is not None else None
        if self.avatar is not None and solver.R > 1:
            raise ConfigError(f"bank {self.bank.name}: an avatar's morph targets take one weight each, but the solver "
                              f"blends {solver.R} face regions; solve the whole face (regions=off, the default on a "
                              "rig bank)")
        self.skeleton = skeleton(bank)
        self._moving = [j for j in range(1, len(self.skeleton.names))]  # the root joint never turns
        self.count = 0
        self.last = None  # (solved weights (R, K), FP targets) of the newest frame
        self._warm()

    def _warm(self) -> None:
        """Solve one frame that moves every FAP, then forget it: the solver's first real frame loads its compiled
        kernels (most of a second), which would otherwise stall the first frames a viewer sees."""
        warm = FapToMotion(self.bank.fp_ids, self.bank.fapu)
        self.solver.reset()
        self.solver.solve(warm(FapFrame(0, np.ones(N_FAPS, bool), np.full(N_FAPS, 50.0))))
        self.solver.reset()

    def hello(self) -> dict:
        """The first message a viewer gets."""
        out = {"type": "hello", "bank": self.bank.name, "labels": list(self.bank.labels),
               "regions": list(self.bank.region_names) if self.solver.R > 1 else ["face"],
               "layout": self.solver.layout if self.solver.R > 1 else None,
               "targets": [[int(k), int(r)] for k, r in zip(self.layout.entry, self.layout.region, strict=True)],
               "target_names": list(self.layout.names), "joints": list(self.skeleton.names), "fps": self.fps}
        if self.avatar is not None:
            out.update(targets=[], target_names=[], joints=[], avatar=self._avatar_hello())
        return out

    def _avatar_hello(self) -> dict:
        from scipy.spatial import ConvexHull, QhullError

        from ..pipeline.prepare import framing_vertices

        av = self.avatar
        meshes = {str(m): [[[int(k), round(float(mix[k, t]), POSE_DECIMALS)] for k in np.flatnonzero(mix[:, t])]
                           for t in range(mix.shape[1])] for m, mix in av.mix.items()}
        framed = framing_vertices(self.bank)
        points = self.bank.neutral if framed is None else self.bank.neutral[framed]
        try:
            points = points[ConvexHull(points).vertices]  # the framing's farthest points are the hull's
        except (QhullError, ValueError):  # flat or too few points: all of them
            pass
        return {"file": os.path.basename(av.source), "meshes": meshes, "nodes": [int(k) for k in av.nodes],
                "to_rig": np.round(av.rig_to_file.T, POSE_DECIMALS).ravel().tolist(),
                "frame": np.round(points, POSE_DECIMALS).tolist()}

    def solve(self, frame: FapFrame, t: float) -> dict:
        """The ``frame`` message of one FAP frame at stream time ``t`` seconds."""
        if self.learning:
            self.conv.learn(frame.mask)
        targets = self.conv(frame)
        sol = self.solver.solve(targets)
        self.last = (sol.weights, targets)
        msg = {"type": "frame", "frame": self.count, "t": round(float(t), POSE_DECIMALS),
               "source_frame": int(frame.number),
               "weights": np.round(sol.weights, WEIGHT_DECIMALS).tolist(),
               "head": np.round(targets.head, POSE_DECIMALS).tolist(),
               "eyes": np.round(targets.eyes, POSE_DECIMALS).tolist(),
               "thrust": np.round(targets.thrust, POSE_DECIMALS).tolist()}
        if self.avatar is not None:
            poses = self.avatar.pose(targets.head, targets.eyes, targets.thrust)
            msg["nodes"] = {str(k): np.round(q, POSE_DECIMALS).tolist() for k, (q, _) in poses.items()}
            moved = {str(k): np.round(t, POSE_DECIMALS).tolist() for k, (_, t) in poses.items() if t is not None}
            if moved:
                msg["node_translations"] = moved
        else:
            rot, trans = self.skeleton.pose(targets.head[None], targets.eyes[None], targets.thrust[None])
            names = self.skeleton.names
            msg["joints"] = {names[j]: np.round(rot[0, j], POSE_DECIMALS).tolist() for j in self._moving}
            if np.any(targets.thrust):
                msg["translations"] = {names[j]: np.round(trans[0, j], POSE_DECIMALS).tolist()
                                       for j in self.skeleton.eye_joint.values()}
        self.count += 1
        return msg


class ArkitFeed:
    """ARKit-52 weights of the live frames, for the viewers that ask for them (the module's text): on an ARKit-named
    bank solved one weight per entry, the solved entries' own (:func:`~fapstream.bank.arkit.arkit_weights`); on any
    other bank the fitted mapping of an ARKit weights output (``weights.csv``): every frame solved again on
    :data:`~fapstream.bank.arkit.FITTED_BANK` with the default solver, by a second :class:`LiveSolver` that
    :meth:`prepare` builds (blocking: it loads that bank and warms its solver, so the server runs it off its loop
    when the first viewer asks). That solver learns every frame's FAP mask but solves only frames some viewer
    takes, starting afresh after a gap."""

    def __init__(self, live: LiveSolver, seed: int = 0):
        self.live = live
        self.seed = seed
        self.direct = is_arkit(live.bank) and live.solver.R == 1
        self.fitted: LiveSolver | None = None
        self._gap = False  # frames went by unsolved: the fitted solver starts afresh

    @property
    def ready(self) -> bool:
        """Whether :meth:`frame` can answer now (direct, or the fitted solver built)."""
        return self.direct or self.fitted is not None

    def prepare(self) -> None:
        """Build the fitted mapping's solver (a no-op when direct or built); ConfigError/BankError if it cannot be."""
        if self.ready:
            return
        from ..bank.sources import load_bank
        from ..pipeline.options import PlayOptions
        from ..solvers.base import make_solver

        live = self.live
        bank = load_bank(FITTED_BANK)
        solver = make_solver(PlayOptions().solver, bank, seed=self.seed, fields=False)
        fitted = LiveSolver(bank, solver, live.masked, live.used, live.fps)
        if live.learning:
            fitted.conv.learn(live.conv.used)  # the FAPs the stream used while this was built
        self._gap = True
        self.fitted = fitted

    @property
    def bank(self) -> Bank:
        """The ARKit-named bank the weights come from."""
        return self.live.bank if self.direct else self.fitted.bank

    def hello(self) -> dict:
        """The hello's ``arkit`` field (once :attr:`ready`)."""
        if self.direct:
            how = f"bank {self.bank.name}: its ARKit-named entries"
        else:
            why = f"blends {self.live.solver.R} face regions" if is_arkit(self.live.bank) else "names no ARKit shapes"
            how = (f"a fitted mapping: bank {self.live.bank.name} {why}, so the stream is solved again on "
                   f"{FITTED_BANK} (solver {self.fitted.solver.name})")
        return {"names": list(ARKIT_NAMES), "source": how, "missing": missing_shapes(self.bank)}

    def skip(self, frame: FapFrame) -> None:
        """A frame no viewer takes ARKit weights of: learned, not solved."""
        if self.fitted is not None:
            if self.fitted.learning:
                self.fitted.conv.learn(frame.mask)
            self._gap = True

    def frame(self, frame: FapFrame, t: float) -> dict:
        """The frame's ``arkit`` field, after :meth:`LiveSolver.solve` has solved it (the module's text)."""
        if self.direct:
            weights, targets = self.live.last
        else:
            if self._gap:
                self.fitted.solver.reset()
                self._gap = False
            self.fitted.solve(frame, t)
            weights, targets = self.fitted.last
        w = arkit_weights(self.bank, np.asarray(weights)[0][None], targets.eyes[None])[0]
        head, eyes = livelink_angles(targets.head[None], targets.eyes[None])
        return {"weights": {n: round(float(v), WEIGHT_DECIMALS) for n, v in zip(ARKIT_NAMES, w, strict=True)},
                "head": (np.round(head[0], POSE_DECIMALS) + 0.0).tolist(),  # + 0.0: no -0.0 from the sign flips
                "eyes": (np.round(eyes[0], POSE_DECIMALS) + 0.0).tolist()}
