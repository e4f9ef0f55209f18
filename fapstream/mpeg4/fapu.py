"""Facial Animation Parameter Units (FAPU): face-relative distances measured on the neutral face.

Each linear FAPU is a neutral-face distance ``X0`` (model units) divided by 1024; the angle unit AU
is 1e-5 rad. The distances:

- ES0   eye separation: pupil centres, 3.5.x - 3.6.x
- IRISD0 iris diameter: upper to lower eyelid, 3.1.y - 3.3.y (mean with the right eye, 3.2 - 3.4)
- ENS0  eye - nose separation: pupil height to the bottom middle of the nose, 3.5.y - 9.15.y
- MNS0  mouth - nose separation: bottom of the nose to the inner upper lip, 9.15.y - 2.2.y
- MW0   mouth width: outer lip corners, 8.3.x - 8.4.x
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping

import numpy as np

from ..errors import BankError

AU_RAD = 1e-5  # radians per angle unit
FAPU_STEPS = 1024.0
UNITS = ("ES", "IRISD", "ENS", "MNS", "MW", "AU")

# FPs needed to measure the FAPU on a neutral face
REQUIRED_FPS = ("3.1", "3.3", "3.5", "3.6", "9.15", "2.2", "8.3", "8.4")


@dataclass(frozen=True)
class Fapu:
    """The five neutral-face distances in model units (before dividing by 1024)."""

    ES0: float
    IRISD0: float
    ENS0: float
    MNS0: float
    MW0: float

    def unit(self, name: str | None) -> float:
        """Model units (or radians, for AU) per one FAP value of the named FAPU."""
        if name == "AU":
            return AU_RAD
        if name in ("ES", "IRISD", "ENS", "MNS", "MW"):
            return getattr(self, name + "0") / FAPU_STEPS
        raise KeyError(f"FAP unit {name!r} has no scale (expected one of {', '.join(UNITS)})")

    def as_dict(self) -> dict[str, float]:
        """The five distances as a plain dict (``{"ES0": ..., ...}``), model units."""
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, float]) -> "Fapu":
        """Build from a ``{"ES0": ..., "IRISD0": ..., ...}`` mapping."""
        return cls(**{k: float(d[k]) for k in ("ES0", "IRISD0", "ENS0", "MNS0", "MW0")})


def fapu_from_points(points: Mapping[str, np.ndarray]) -> Fapu:
    """Measure the FAPU from neutral-face FP positions (``{"3.5": (3,), ...}``, MPEG-4 axes, model units)."""
    missing = [p for p in REQUIRED_FPS if p not in points]
    if missing:
        raise BankError(f"cannot measure FAPU: the face has no feature point {', '.join(missing)}")
    P = {k: np.asarray(v, dtype=float) for k, v in points.items()}
    irisd = [P["3.1"][1] - P["3.3"][1]]
    if "3.2" in P and "3.4" in P:
        irisd.append(P["3.2"][1] - P["3.4"][1])
    values = Fapu(
        ES0=float(P["3.5"][0] - P["3.6"][0]),
        IRISD0=float(np.mean(irisd)),
        ENS0=float(P["3.5"][1] - P["9.15"][1]),
        MNS0=float(P["9.15"][1] - P["2.2"][1]),
        MW0=float(P["8.3"][0] - P["8.4"][0]),
    )
    for k, v in values.as_dict().items():
        if not np.isfinite(v) or v <= 0:
            raise BankError(
                f"FAPU {k} measured as {v:.6g} model units; expected a positive distance "
                "(check the FP map: left points must be at +x, up is +y)"
            )
    return values
