"""``fapplay serve [SOURCE]``: solve FAP frames as they arrive and send them to browser viewers."""

from __future__ import annotations

import argparse
import sys

from .common import add_verbosity, play_options, print_summary


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``serve`` parser (its limits' defaults are the server's own)."""
    from ..live.pacing import QUEUE_FRAMES
    from ..live.server import ServeConfig
    from ..live.sources import CLOCKS
    from ..pipeline.options import add_flags

    d = ServeConfig()
    p = sub.add_parser("serve", help="play FAP frames live to browser viewers",
                       description="Solve FAP frames as they arrive and send them to viewers: open the printed URL "
                                   "in a browser. Frames come from SOURCE (a .fap file played at its frame rate, - "
                                   "for stdin, tcp:PORT for a plain TCP socket on 127.0.0.1, "
                                   "stomp://HOST:PORT/topic/NAME for an ActiveMQ topic such as Greta's greta.FAP; pip "
                                   "install 'fapstream[greta]') and from WebSocket "
                                   "senders on /ingest (.fap text: an optional header, a mask line and a value line "
                                   "per frame). Ctrl-C ends the session (and writes --record).",
                       epilog="examples:\n  fapplay serve samples/speech.fap --loop\n"
                              "  cat samples/smile.fap | fapplay serve -\n"
                              "  fapplay serve tcp:9000 --record session.mp4\n"
                              "  fapplay serve stomp://127.0.0.1:61613/topic/greta.FAP --record greta.fap   # Greta\n"
                              "  fapplay serve --host 0.0.0.0 --token s3cret   # reachable from other machines",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", nargs="?", help="a .fap file, - (stdin), tcp:PORT or stomp://HOST:PORT/topic/NAME "
                                             "[none: /ingest only]")
    p.add_argument("--host", default=d.host, help=f"address to listen on [{d.host}; anything else needs --token]")
    p.add_argument("--port", type=int, default=d.port, help=f"port [{d.port}; 0 = any free port]")
    p.add_argument("--token", help="a secret every client must send (?token=... or the X-Fapstream-Token header)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="let WebSockets in from this web origin too (http://host:port; repeatable) [only the "
                        "server's own pages]")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="answer requests for this host name too (repeatable) [loopback names and the --host "
                        "address: other names are refused, against DNS rebinding]")
    p.add_argument("--loop", action="store_true", help="play a .fap SOURCE again and again")
    p.add_argument("--clock", choices=CLOCKS, default=CLOCKS[0],
                   help="a stomp:// SOURCE's timing: received = each burst from its first frame's arrival, greta = "
                        "frame N at N/25 s on Greta's own clock, pauses between messages kept [received]")
    p.add_argument("--record", metavar="OUT.fap|OUT.mp4|OUT.glb",
                   help="write what was played when the session ends (.fap: the frames received, re-timed to a "
                        "regular rate; any player output is rendered from that)")
    p.add_argument("--max-viewers", type=int, default=d.max_viewers, help=f"viewers at once [{d.max_viewers}]")
    p.add_argument("--max-senders", type=int, default=d.max_senders, help=f"senders at once [{d.max_senders}]")
    p.add_argument("--max-message", type=int, default=d.max_message,
                   help=f"bytes of one /ingest text message [{d.max_message}]")
    p.add_argument("--max-audio", type=int, default=d.max_audio,
                   help=f"bytes of one audio clip a sender hands to the viewers [{d.max_audio}]")
    p.add_argument("--queue", type=int, default=QUEUE_FRAMES,
                   help=f"frames a sender may run ahead of playback before it waits [{QUEUE_FRAMES}]")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (flags override the file)")
    add_flags(p, "serve")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Serve until Ctrl-C (or the source ends), then print the session's statistics."""
    from ..live.server import ServeConfig
    from ..live.session import serve

    if args.record and args.config:
        from ..live.session import record_files
        from ..util.paths import check_distinct

        check_distinct({"config": args.config}, record_files(args.record))  # the session checks the rest
    opts = play_options(args, "serve")
    config = ServeConfig(host=args.host, port=args.port, token=args.token, max_viewers=args.max_viewers,
                         max_senders=args.max_senders, max_message=args.max_message, max_audio=args.max_audio,
                         queue_frames=args.queue, allow_origin=tuple(args.allow_origin),
                         allow_host=tuple(args.allow_host))

    def ready(url):
        hint = f"?token={args.token}" if args.token else ""
        print(f"fapplay: serving {args.source or '/ingest only'} at {url}{hint} (Ctrl-C to stop)", file=sys.stderr,
              flush=True)

    stats = serve(args.source, opts, config, loop=args.loop, record=args.record, on_ready=ready, clock=args.clock)
    lat = stats["latency_ms"]
    rec = f"; recorded {stats['record']}" if stats["record"] else ""
    print_summary(args, f"served {stats['frames']} frames, latency median {lat['median']} ms, p99 {lat['p99']} ms, "
                        f"{stats['errors']} bad input(s){rec}")
    return 0
