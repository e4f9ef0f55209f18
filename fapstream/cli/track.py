"""``fapplay track VIDEO -o out.fap``: a face in a video tracked into an MPEG-4 FAP stream (or played straight onto
another face, or sent live to a running serve)."""

from __future__ import annotations

import argparse
import os

from .common import add_verbosity, play_options, print_summary


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``track`` parser."""
    from ..pipeline.options import add_flags

    p = sub.add_parser("track", help="track a face in a video into a FAP stream",
                       description="Track the face in a video (any file FFmpeg reads, an image sequence such as "
                                   "frames/%04d.png, or a camera /dev/videoN) with MediaPipe FaceMesh (pip install "
                                   "'fapstream[track]'; Apache-2.0, its models inside its wheel, offline) and write "
                                   "the MPEG-4 FAPs it shows: the neutral face gives the FAPU, head pose is "
                                   "removed and written as FAPs 48-50, gaze as 23-26, and a One-Euro filter "
                                   "smooths the values.",
                       epilog="examples:\n  fapplay track talk.mp4 -o talk.fap --json-report talk.json\n"
                              "  fapplay track talk.mp4 -o on_ict.mp4 --bank ict      # their face, ICT's head\n"
                              "  fapplay track talk.mp4 -o talk.fap --overlay tracked.mp4\n"
                              "  fapplay track /dev/video0 --to ws://127.0.0.1:8765/ingest",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("video", help="a video file, an image-sequence pattern (frames/%%04d.png) or /dev/videoN")
    p.add_argument("-o", "--output", help="a .fap to write, or a player output (clip.mp4, clip.glb, ...) to play "
                                          "the tracked stream to")
    p.add_argument("--fap", metavar="OUT.fap", help="also write the FAP stream")
    p.add_argument("--json-report", metavar="R.json", help="write the report: frames, tracked frames, fps, the "
                                                           "neutral, per-frame confidence")
    p.add_argument("--overlay", metavar="OUT.mp4", help="write the video with the landmarks and FPs drawn")
    p.add_argument("--neutral-frame", type=int, metavar="K",
                   help="the picture (from 0) showing the face at rest [the first with a closed mouth]")
    p.add_argument("--filter-cutoff", type=float, metavar="HZ",
                   help="the One-Euro filter's cut-off at rest, 0 for none [3]")
    p.add_argument("--fps", type=float, help="frame rate of an image sequence [25] (a video is timed by its own "
                                             "pictures' times)")
    p.add_argument("--max-side", type=int, metavar="PX", help="scale larger pictures down to this [1280]")
    p.add_argument("--to", metavar="URL",
                   help="send each frame as it is tracked, in real time: to a running fapplay serve "
                        "(ws://HOST:PORT/ingest) or a Greta topic (stomp://HOST:PORT/topic/greta.FAP)")
    p.add_argument("--token", help="the server's token, with --to")
    p.add_argument("--config", metavar="FILE.yaml", help="play options from YAML (flags override the file)")
    add_flags(p, "track")
    add_verbosity(p)
    return p


def run(args) -> int:
    """Track, write, play; send with --to."""
    import contextlib

    from ..errors import ConfigError
    from ..pipeline.outputs import is_fap_path
    from ..pipeline.track import track_video

    if not (args.output or args.fap or args.json_report or args.overlay or args.to):
        raise ConfigError("nothing to write: give -o OUT (a .fap or a player output), --fap, --json-report, "
                          "--overlay or --to URL")
    if args.max_side is not None and args.max_side < 64:
        raise ConfigError(f"--max-side {args.max_side}: expected at least 64 pixels")
    options = play_options(args, "track") if args.output and not is_fap_path(args.output) else None
    with contextlib.ExitStack() as stack:
        on_frame = on_end = None
        if args.to:
            from ..live.send import sender_for

            sender = stack.enter_context(sender_for(args.to, os.path.basename(args.video) or "camera",
                                                    token=args.token))
            on_frame, on_end = sender.send, sender.close  # sent in full before any file is written
        done = track_video(args.video, args.output, fap=args.fap, report=args.json_report, overlay=args.overlay,
                           options=options, neutral_frame=args.neutral_frame, cutoff=args.filter_cutoff,
                           fps=args.fps, max_side=args.max_side, on_frame=on_frame, on_end=on_end)
    r = done.report
    what = [f"{r['tracked_frames']} of {r['frames']} pictures tracked at {r['fps']:g} fps (neutral: picture "
            f"{r['neutral_frame']})"]
    if r["several_faces"]:
        what.append(f"{r['several_faces']} with several faces (the largest tracked)")
    wrote = [p for p in (args.output, args.fap, args.json_report, args.overlay) if p]
    if wrote:
        what.append("wrote " + ", ".join(wrote))
    if args.to:
        what.append(f"sent to {args.to}")
    print_summary(args, "; ".join(what))
    return 0
