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
"""

from __future__ import annotations

import numpy as np

from ..bank.bank import Bank
from ..errors import ConfigError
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
        # a file's FAP set is known before it plays; a live stream learns it as frames arrive
        self.learning = used is None
        self.conv = FapToMotion(bank.fp_ids, bank.fapu, masked=masked, used=() if used is None else used)
        self.layout = target_layout(self.bank, SPLIT if solver.R > 1 else WHOLE)
        self.skeleton = skeleton(bank)
        self._moving = [j for j in range(1, len(self.skeleton.names))]  # the root joint never turns
        self.count = 0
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
        return {"type": "hello", "bank": self.bank.name, "labels": list(self.bank.labels),
                "regions": list(self.bank.region_names) if self.solver.R > 1 else ["face"],
                "layout": self.solver.layout if self.solver.R > 1 else None,
                "targets": [[int(k), int(r)] for k, r in zip(self.layout.entry, self.layout.region, strict=True)],
                "target_names": list(self.layout.names), "joints": list(self.skeleton.names), "fps": self.fps}

    def solve(self, frame: FapFrame, t: float) -> dict:
        """The ``frame`` message of one FAP frame at stream time ``t`` seconds."""
        if self.learning:
            self.conv.learn(frame.mask)
        targets = self.conv(frame)
        sol = self.solver.solve(targets)
        rot, trans = self.skeleton.pose(targets.head[None], targets.eyes[None], targets.thrust[None])
        names = self.skeleton.names
        msg = {"type": "frame", "frame": self.count, "t": round(float(t), POSE_DECIMALS),
               "source_frame": int(frame.number),
               "weights": np.round(sol.weights, WEIGHT_DECIMALS).tolist(),
               "head": np.round(targets.head, POSE_DECIMALS).tolist(),
               "eyes": np.round(targets.eyes, POSE_DECIMALS).tolist(),
               "thrust": np.round(targets.thrust, POSE_DECIMALS).tolist(),
               "joints": {names[j]: np.round(rot[0, j], POSE_DECIMALS).tolist() for j in self._moving}}
        if np.any(targets.thrust):
            msg["translations"] = {names[j]: np.round(trans[0, j], POSE_DECIMALS).tolist()
                                   for j in self.skeleton.eye_joint.values()}
        self.count += 1
        return msg
