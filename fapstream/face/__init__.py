"""The face model every rig becomes: :class:`~.rig.Rig` (neutral mesh, action-unit targets, FP map, parts,
pivot), the action-unit vocabulary (:mod:`.aus`), rigid head and eye motion (:mod:`.pose`) and the
geometric checks of an FP map (:mod:`.fpcheck`).

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`.
"""
