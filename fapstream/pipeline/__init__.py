"""The pipeline every front end shares: play options declared once (:mod:`.options`) and their YAML form
(:mod:`.config`), preparing a play (:mod:`.prepare`), solving a stream into compact records and reading
solved frames back (:mod:`.frames`), outputs chosen by extension (:mod:`.outputs`), provenance and
manifests (:mod:`.provenance`), and the front ends built from those: ``play`` (:mod:`.play`), golden-frame
checks (:mod:`.goldens`), batches (:mod:`.batch`, with :mod:`.batch_resume`, :mod:`.batch_exec`,
:mod:`.batch_report`), mesh export (:mod:`.export`) and timed phones played with their sound (:mod:`.speech`).

May import: everything below it (:mod:`fapstream.errors`, ``util``, ``mpeg4``, ``face``, ``head``,
``importers``, ``bank``, ``solvers``, ``render``, ``gltf``, ``speech``, :mod:`fapstream.imagecmp`); never
:mod:`fapstream.cli` or :mod:`fapstream.testing`.
"""
