"""Faces from files: ICT-FaceKit (:mod:`.ict`), a folder of meshes with one topology (:mod:`.meshdir`), and
OBJ/PLY reading and writing that keeps vertex order (:mod:`.meshio`). Each importer returns a
:class:`fapstream.face.rig.Rig`.

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`, :mod:`fapstream.face`.
"""
