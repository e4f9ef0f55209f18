"""The MPEG-4 facial animation layer: FAP and FDP tables, FAPU, .fap files, FAP -> feature-point motion, and
summaries of .fap files (:mod:`.info`).

Pure: no rendering, no faces. May import: :mod:`fapstream.errors`, :mod:`fapstream.util`.
"""

from .fapfile import (
                      Expression,
                      FapFrame,
                      FapHeader,
                      FapReader,
                      FapStream,
                      FrameFeed,
                      Viseme,
                      format_frame,
                      open_fap,
                      parse_fap,
                      read_fap,
                      write_fap,
)
from .faps import EXPRESSIONS, FAPS, N_FAPS, VISEMES, Fap, fap
from .fapu import AU_RAD, Fapu, fapu_from_points
from .fdp import FEATURE_POINTS, FP_IDS, SURFACE_FPS, FeaturePoint, feature_point
from .motion import DEFAULT_MASKED, MASKED_POLICIES, FapToMotion, FrameTargets, stream_fap_set

__all__ = [
    "AU_RAD", "DEFAULT_MASKED", "EXPRESSIONS", "Expression", "FAPS", "FEATURE_POINTS", "FP_IDS", "Fap",
    "FapFrame", "FapHeader", "FapReader", "FrameFeed", "FapStream", "FapToMotion", "Fapu", "FeaturePoint",
    "FrameTargets", "MASKED_POLICIES", "N_FAPS", "SURFACE_FPS", "VISEMES", "Viseme", "fap", "fapu_from_points",
    "feature_point", "format_frame", "open_fap", "parse_fap", "read_fap", "stream_fap_set", "write_fap",
]
