"""fapstream: an MPEG-4 facial animation player.

A FAP stream fixes how the feature points move; fapstream finds, frame by frame, the blend of an
expression bank's meshes whose feature-point motion matches (a genetic algorithm, after Zhu & Lee),
and renders the result offscreen to video.
"""

__version__ = "0.1.0"

import logging as _logging

# a library stays quiet unless the application configures logging (the CLI does)
_logging.getLogger(__name__).addHandler(_logging.NullHandler())
