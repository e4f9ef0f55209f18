"""Faces from files: ICT-FaceKit (:mod:`.ict`), a folder of meshes with one topology (:mod:`.meshdir`), glTF and
VRM avatars with their morph targets (:mod:`.avatar`), and OBJ/PLY reading and writing that keeps vertex order
(:mod:`.meshio`). Each importer returns a :class:`fapstream.face.rig.Rig`.

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`, :mod:`fapstream.face`,
:mod:`fapstream.arkit` (ARKit names of an avatar's targets).
"""

AVATAR_SUFFIXES = (".glb", ".gltf", ".vrm")  # files :mod:`.avatar` reads (here: a rig word's check needs no loader)
