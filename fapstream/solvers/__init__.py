"""Solvers: one frame's FP targets in, bank weights per region (or a displacement) out. The interface, the
registry and the shared rules live in :mod:`.base` (``SOLVERS``, ``@register``, ``make_solver``); each
solver is a module of its own; the residual step after a blend is :mod:`.residual`; the compiled inner loops
are in :mod:`.kernels`; :mod:`.evaluate` compares them on banks with known ground truth.

May import: :mod:`fapstream.errors`, :mod:`fapstream.util`, :mod:`fapstream.mpeg4`, :mod:`fapstream.face`,
:mod:`fapstream.bank`.
"""
