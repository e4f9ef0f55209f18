"""The face model every rig becomes: :class:`~.rig.Rig` (neutral mesh, action-unit targets, FP map, parts,
pivot), the action-unit vocabulary (:mod:`.aus`), rigid head and eye motion (:mod:`.pose`), the geometric
checks of an FP map (:mod:`.fpcheck`), the MPEG-4 FPs found on a face from its geometry and ARKit-named targets
(:mod:`.fpfind`), contact rules of touching parts (:mod:`.contact`) and whether a posed mesh holds together
(:mod:`.integrity`).

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`.
"""
