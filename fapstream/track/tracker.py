"""Video to MPEG-4 FAP frames: pictures through FaceMesh, the neutral face found, each frame analysed and
filtered.

:class:`Tracker` takes pictures in order (:meth:`Tracker.feed`) and gives :class:`TrackedFrame`\\ s as soon as
they can be known; :func:`track` runs one over a :mod:`.video` source. The steps:

- **Faces**: FaceMesh in tracking mode, looking for up to ``max_faces``; with several, the largest is tracked
  (the count is kept per frame for the report).
- **The neutral**: the picture ``neutral_frame`` when given; otherwise the first tracked picture with a closed
  mouth (inner lips apart by at most :data:`NEUTRAL_MOUTH` inter-ocular distances), averaged with the pictures of
  the pictures of the next :data:`NEUTRAL_SPAN` seconds up to the first that moves (a landmark farther than
  :data:`NEUTRAL_STILL` inter-ocular distances from it): one picture's landmarks carry a pixel of noise, which
  would stay in every FAP.
  Frames before it wait for it; a source with no closed mouth in its first :data:`NEUTRAL_WAIT` seconds takes
  the most closed one so far.
  The neutral gives the FAPU and is the zero of every FAP, head pose included.
- **Analysis**: :class:`.analysis.FapAnalyser`; then the One-Euro filter (:mod:`.filter`, ``cutoff`` Hz at rest,
  None: off) over the FAP values, timed by the pictures' own times.
- **Timing**: a picture at time t is frame ``round(t * fps)`` of the stream; a picture landing on the number of
  the one before it (a variable frame rate's jitter) is dropped and counted.
- **No face**: the frame is written with no FAP transmitted (the player's masked policy decides what that
  means: zero, hold or free) and counted.
- **Confidence**: ``1 - residual / RESIDUAL_ZERO`` clipped to 0..1, the residual being the head-pose fit's
  (:class:`.analysis.Pose`): 1 for a skull that moved rigidly, 0 at :data:`RESIDUAL_ZERO` ES0 of misfit; 0 with
  no face.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from ..errors import FapstreamError
from ..mpeg4.fapfile import FapFrame
from .analysis import FapAnalyser, mouth_opening
from .facemesh import inter_ocular
from .filter import OneEuro

NEUTRAL_MOUTH = 0.03  # inter-ocular distances: a closed mouth
NEUTRAL_WAIT = 2.0  # seconds: how long to wait for a closed mouth before taking the most closed
NEUTRAL_SPAN = 0.4  # seconds: the pictures after the neutral that are averaged with it when they are at rest
NEUTRAL_STILL = 0.015  # inter-ocular distances: the farthest landmark of a picture at rest from the neutral
RESIDUAL_ZERO = 0.05  # ES0: the head-pose fit's residual at which confidence reaches 0
DEFAULT_CUTOFF = 3.0  # Hz: the One-Euro filter's cut-off at rest
DEFAULT_BETA = 0.01  # its speed coefficient (Hz per FAPU/s)


@dataclass
class TrackedFrame:
    """One picture's outcome."""

    index: int  # the picture's place in the source, from 0
    time: float  # seconds from the first picture
    frame: FapFrame | None  # None: the picture was dropped (its number taken by the one before)
    faces: int  # how many faces FaceMesh found
    confidence: float
    landmarks: np.ndarray | None  # (478, 3) FaceMesh pixels of the tracked face


@dataclass
class Tracker:
    """Pictures to FAP frames (see the module docstring). ``fps``: the stream's frame rate."""

    fps: float
    neutral_frame: int | None = None
    cutoff: float | None = DEFAULT_CUTOFF
    beta: float = DEFAULT_BETA
    max_faces: int = 4
    correct_pose: bool = True  # the head-angle correction of FaceMesh's bias (:class:`.analysis.FapAnalyser`)
    detector: Callable | None = None  # pictures -> list of (478, 3) faces, largest first (FaceMesh.faces)
    analyser: FapAnalyser | None = field(default=None, init=False)
    neutral_index: int | None = field(default=None, init=False)
    neutral_pictures: int = field(default=1, init=False)  # how many pictures the neutral averages
    dropped: int = field(default=0, init=False)

    def __post_init__(self):
        if self.detector is None:
            from .facemesh import FaceMesh

            self._mesh = FaceMesh(video=True, max_faces=self.max_faces)
            self.detector = self._mesh.faces
        else:
            self._mesh = None
        self._filter = OneEuro(self.cutoff, self.beta) if self.cutoff else None
        self._waiting: list[tuple[int, float, int, np.ndarray | None]] = []
        self._last_number: int | None = None

    def close(self) -> None:
        """Free the model."""
        if self._mesh is not None:
            self._mesh.close()
            self._mesh = None

    # -- pictures in --------------------------------------------------------------------------------
    def feed(self, index: int, t: float, rgb: np.ndarray) -> list[TrackedFrame]:
        """Track one picture; returns the frames that are now known (none while the neutral is awaited)."""
        faces = self.detector(rgb)
        landmarks = faces[0] if faces else None
        self._waiting.append((index, t, len(faces), landmarks))
        if self.analyser is None:
            self._choose_neutral(final=False)
            if self.analyser is None:
                return []
        return self._flush()

    def finish(self) -> list[TrackedFrame]:
        """The frames still waiting, once the source has ended."""
        if self.analyser is None:
            self._choose_neutral(final=True)
        return self._flush()

    # -- the neutral --------------------------------------------------------------------------------
    def _choose_neutral(self, final: bool) -> None:
        tracked = [(i, t, lm) for i, t, _, lm in self._waiting if lm is not None]
        pick = None
        if self.neutral_frame is not None:
            pick = next((lm for i, _, lm in tracked if i == self.neutral_frame), None)
            seen = any(i == self.neutral_frame for i, *_ in self._waiting)
            if pick is None and (seen or final):
                why = "has no face" if seen else "is past the source's end"
                raise FapstreamError(f"neutral frame {self.neutral_frame}: the picture {why}; choose a picture "
                                     "showing the face at rest")
        elif tracked:
            closed = [k for k, (_, _, lm) in enumerate(tracked) if mouth_opening(lm) <= NEUTRAL_MOUTH]
            if closed:
                first = closed[0]
            elif final or self._waiting[-1][1] - self._waiting[0][1] >= NEUTRAL_WAIT:
                first = min(range(len(tracked)), key=lambda k: mouth_opening(tracked[k][2]))
            else:
                return
            t_first = tracked[first][1]
            if not final and self._waiting[-1][1] < t_first + NEUTRAL_SPAN:
                return  # the pictures after it are awaited, to average those at rest with it
            rest = tracked[first][2]
            scale = inter_ocular(rest)
            still = []
            for _, t, lm in tracked[first:]:  # up to the first picture that moves
                moved = np.sqrt(np.sum((lm - rest) ** 2, axis=1)).max()
                if t > t_first + NEUTRAL_SPAN or moved > NEUTRAL_STILL * scale:
                    break
                still.append(lm)
            pick = np.mean(still, axis=0)
            self.neutral_index = tracked[first][0]
            self.neutral_pictures = len(still)
        elif final:
            raise FapstreamError("no face found in any picture (expected a video of a face)")
        if pick is not None:
            self.analyser = FapAnalyser(pick, correct_pose=self.correct_pose)
            if self.neutral_index is None:
                self.neutral_index = next(i for i, _, lm in tracked if lm is pick)

    # -- frames out ---------------------------------------------------------------------------------
    def _flush(self) -> list[TrackedFrame]:
        out = []
        for index, t, count, landmarks in self._waiting:
            out.append(self._analyse(index, t, count, landmarks))
        self._waiting.clear()
        return out

    def _analyse(self, index: int, t: float, count: int, landmarks: np.ndarray | None) -> TrackedFrame:
        number = int(round(t * self.fps))
        if self._last_number is not None and number <= self._last_number:
            self.dropped += 1
            return TrackedFrame(index, t, None, count, 0.0, landmarks)
        self._last_number = number
        if landmarks is None:
            raw, confidence = np.full(68, np.nan), 0.0
        else:
            raw, residual = self.analyser.values(landmarks)
            confidence = float(np.clip(1.0 - residual / RESIDUAL_ZERO, 0.0, 1.0))
        values = self._filter(t, raw) if self._filter is not None else raw
        keep = np.isfinite(values)
        frame = FapFrame.from_values(number, {int(n) + 1: float(np.round(values[n])) for n in np.flatnonzero(keep)})
        return TrackedFrame(index, t, frame, count, confidence, landmarks)


@dataclass
class TrackResult:
    """A tracked source: its frames (pictures that were not dropped, in order) and the report."""

    frames: list[TrackedFrame]
    report: dict


def track_frames(source, tracker: Tracker) -> Iterator[TrackedFrame]:
    """Every picture of ``source`` ((time, RGB) pairs) through ``tracker``, as the frames become known."""
    index = -1
    for index, (t, rgb) in enumerate(source):
        yield from tracker.feed(index, t, rgb)
    yield from tracker.finish()


def report(path: str | os.PathLike, info, tracker: Tracker, frames: Iterable[TrackedFrame]) -> dict:
    """The JSON report of a tracked source: counts, timing, the neutral, the FAPU and a row per picture."""
    frames = list(frames)
    a = tracker.analyser
    return {
        "video": os.fspath(path),
        "frames": len(frames),
        "tracked_frames": sum(1 for f in frames if f.faces),
        "stream_frames": sum(1 for f in frames if f.frame is not None),
        "fps": tracker.fps,
        "size": [info.width, info.height],
        "scaled_to": list(info.scaled) if info.scaled else None,
        "neutral_frame": tracker.neutral_index,
        "neutral_pictures": tracker.neutral_pictures,
        "several_faces": sum(1 for f in frames if f.faces > 1),
        "dropped_frames": tracker.dropped,
        "fapu": a.fapu.as_dict() if a is not None else None,
        "per_frame": [{"picture": f.index, "frame": f.frame.number if f.frame else None, "time": round(f.time, 4),
                       "faces": f.faces, "confidence": round(f.confidence, 3)} for f in frames],
    }
