"""Expression banks: the versioned bank file (:mod:`.bank`), recipes (:mod:`.recipes`), solving regions
(:mod:`.regions`; the named region layouts, :mod:`.layouts`), the compiled mesh blend (:mod:`.blend`), bank
specs and where rigs and banks come from (:mod:`.sources`: ``BankSpec``, ``load_bank``), summaries and
previews (:mod:`.summary`, :mod:`.preview`), a solved frame as a mesh (:mod:`.posed`), the FAP encoder that turns
meshes on a bank's topology back into a stream (:mod:`.encode`), and ARKit-52 weights in and out of banks whose
entries name them (:mod:`.arkit`).

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`, :mod:`fapstream.face`,
:mod:`fapstream.head` and :mod:`fapstream.importers` (as rig sources), :mod:`fapstream.arkit` (ARKit-named
entries), and :mod:`fapstream.render` and :mod:`fapstream.track` (previews, and the landmark model that checks an
avatar's FPs).
"""
