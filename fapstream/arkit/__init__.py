"""ARKit-52, the blendshape set of Apple's face tracking that avatars (VRM "Perfect Sync", glTF characters) and
captures (Live Link Face, MediaPipe) share.

- :mod:`.names`: the one name table: the 52 canonical names in Live Link Face's order, every spelling that names
  them (Apple's, Live Link's, MediaPipe's, ICT-FaceKit's, VRM's), how ICT-FaceKit's split shapes combine, and Live
  Link's head and eye angle columns.
- :mod:`.capture`: :class:`Capture`, ARKit weights over time with head and eye angles; read from Live Link Face
  CSV and named weights in CSV or JSON (MediaPipe's included), written as Live Link CSV and JSON.

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`.
"""

from .capture import (
                      LIVELINK_HEADER,
                      Capture,
                      capture_rate,
                      format_timecode,
                      parse_timecode,
                      read_capture,
                      write_livelink_csv,
                      write_weights_json,
)
from .names import (
                    ANGLES,
                    ARKIT_NAMES,
                    EYE_ANGLES,
                    HEAD_ANGLES,
                    N_ARKIT,
                    canonical,
                    ict_names,
                    is_skipped,
                    join_sides,
                    livelink_name,
                    resolve,
                    split_sides,
                    to_canonical,
                    to_ict,
)

__all__ = [
    "ANGLES", "ARKIT_NAMES", "Capture", "EYE_ANGLES", "HEAD_ANGLES", "LIVELINK_HEADER", "N_ARKIT", "canonical",
    "capture_rate", "format_timecode", "ict_names", "is_skipped", "join_sides", "livelink_name", "parse_timecode",
    "read_capture", "resolve", "split_sides", "to_canonical", "to_ict", "write_livelink_csv", "write_weights_json",
]
