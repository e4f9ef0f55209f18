"""Face tracking with a landmark model the project did not write: MediaPipe FaceMesh (the optional extra
``track``, imported only when used).

- :mod:`.facemesh`: the detector (an RGB picture -> 478 landmarks in pixels), the landmark numbers this
  project reads, and the expression measures of a face against its neutral (brow height, inner-brow gap, lid
  and mouth opening, mouth width, corner height) in inter-ocular distances.

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`.
"""
