"""The built-in procedural head (``--bank default``): signed-distance skin (:mod:`.sdf`), the neutral mesh with
lids, lips, eyes, teeth, tongue and ears (:mod:`.geometry`), muscle-model action units (:mod:`.muscles`),
the FDP map (:mod:`.fpmap`), and the cached rig itself (:mod:`.build`: ``default_rig()``).

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`, :mod:`fapstream.face`.
"""
