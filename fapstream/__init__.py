"""fapstream: an MPEG-4 facial animation player.

A FAP stream fixes how the feature points move; fapstream finds, frame by frame, the blend of an
expression bank's meshes whose feature-point motion matches (a genetic algorithm, after Zhu & Lee),
and renders the result offscreen to video.

    import fapstream

    fapstream.play("samples/smile.fap", "smile.mp4", size="320x240")   # what `fapplay` does
    frames = fapstream.solve("samples/smile.fap")                       # solved frames, streamed

The names below load their modules on first use, so ``import fapstream`` imports nothing heavy.
"""

import logging as _logging
from importlib import metadata as _metadata

from .util.lazy import lazy_exports as _lazy_exports

try:
    __version__ = _metadata.version("fapstream")
except _metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree that was never installed
    __version__ = "0+unknown"

# a library stays quiet unless the application configures logging (the CLI does)
_logging.getLogger(__name__).addHandler(_logging.NullHandler())

# public name -> the module that defines it
_EXPORTS = {
    "play": "api",
    "solve": "api",
    "options": "api",
    "PlayResult": "api",
    "SolvedFrame": "api",
    "PlayOptions": "pipeline.options",
    "read_fap": "mpeg4.fapfile",
    "open_fap": "mpeg4.fapfile",
    "write_fap": "mpeg4.fapfile",
    "FapFrame": "mpeg4.fapfile",
    "load_bank": "bank.sources",
    "Bank": "bank.bank",
    "render_clip": "render.clip",
    "track_video": "pipeline.track",
    "FapstreamError": "errors",
    "ConfigError": "errors",
    "FapFormatError": "errors",
    "MissingDependency": "errors",
}

__all__ = ["__version__", *_EXPORTS]


__getattr__, __dir__ = _lazy_exports(__name__, _EXPORTS)
