"""``fapplay send FILE.fap --to URL``: a stream's frames sent live, to a Greta topic on ActiveMQ (stomp://) or to a
running ``fapplay serve`` (ws://)."""

from __future__ import annotations

import argparse
import os
import time

from ..errors import ConfigError
from .common import add_verbosity, print_summary


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``send`` parser."""
    p = sub.add_parser("send", help="send a .fap stream live to a Greta topic (ActiveMQ) or a running serve",
                       description="Send FILE's frames in real time (each at its time on the stream's clock) to "
                                   "URL: stomp://HOST:PORT/topic/NAME publishes them on an ActiveMQ topic as Greta "
                                   "does, for Greta's players (TextMessages in Greta's FAP text with its properties, "
                                   "frame numbers at 25 fps; pip install 'fapstream[greta]'; the broker's STOMP "
                                   "connector must be enabled); ws://HOST:PORT/ingest sends them to a running "
                                   "fapplay serve.",
                       epilog="examples:\n  fapplay send samples/smile.fap --to stomp://127.0.0.1:61613/topic/greta.FAP\n"
                              "  fapplay send speech.fap --to stomp://127.0.0.1:61613/topic/greta.FAP "
                              "--frames-per-message 25\n"
                              "  fapplay send smile.fap --to ws://127.0.0.1:8765/ingest --burst",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="the .fap stream to send")
    p.add_argument("--to", required=True, metavar="URL",
                   help="stomp://[USER:PASSWORD@]HOST:PORT/topic/NAME (ActiveMQ, Greta's greta.FAP) or "
                        "ws://HOST:PORT/ingest (fapplay serve)")
    p.add_argument("--burst", action="store_true", help="send as fast as the other end takes them [real time]")
    p.add_argument("--frames-per-message", type=int, default=1, metavar="N",
                   help="frames in each STOMP message, Greta's way of sending a stretch at once [1]")
    p.add_argument("--token", help="the server's token, with a ws:// URL")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Send, then say how many frames went and how long it took."""
    from ..live.send import send_stream

    if args.frames_per_message < 1:
        raise ConfigError(f"--frames-per-message {args.frames_per_message}: expected a whole number from 1")
    if not os.path.isfile(args.file):
        raise ConfigError(f"{args.file}: no such .fap file")
    t0 = time.perf_counter()
    n = send_stream(args.to, args.file, token=args.token, realtime=not args.burst,
                    frames_per_message=args.frames_per_message)
    per = "" if args.frames_per_message == 1 else f", {args.frames_per_message} a message"
    print_summary(args, f"sent {n} frames of {os.path.basename(args.file)} to {_shown(args.to)} in "
                        f"{time.perf_counter() - t0:.2f} s{per}")
    return 0


def _shown(url: str) -> str:
    """The URL as printed: a STOMP URL without its password."""
    if url.startswith("stomp:"):
        from ..live.stomp import StompUrl

        return str(StompUrl.parse(url))
    return url
