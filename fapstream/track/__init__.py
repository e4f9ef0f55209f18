"""Face tracking with a landmark model the project did not write: MediaPipe FaceMesh (the optional extra
``track``, imported only when used), and video to MPEG-4 FAP.

- :mod:`.facemesh`: the detector (an RGB picture -> 478 landmarks in pixels; still pictures or a video's frames
  in order), the landmark numbers this project reads, and the expression measures of a face against its neutral
  (brow height, inner-brow gap, lid and mouth opening, mouth width, corner height) in inter-ocular distances.
- :mod:`.fdp`: the authored map from FaceMesh landmarks to MPEG-4 feature points, and the skull's landmarks.
- :mod:`.analysis`: one face's landmarks against its neutral -> FAP values (head pose, linear FAPs, gaze).
- :mod:`.filter`: the One-Euro filter.
- :mod:`.video`: pictures from a video file (PyAV), an image sequence or a camera, timed.
- :mod:`.tracker`: pictures -> FAP frames: the neutral found, each frame analysed and filtered; the report.

What follows a tracked stream (writing it, playing it on a face, the overlay) is
:mod:`fapstream.pipeline.track`.

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`, :mod:`fapstream.face`.
"""
