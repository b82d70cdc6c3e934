"""``facemap protocol``: a recording protocol, its printable sheet and its prompt video.

Registered on the main CLI by ``register``; the handler returns an exit code and raises FaceMapError for user
errors (printed as one line by the main CLI).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FaceMapError
from . import common

if TYPE_CHECKING:
    from ..io.protocol import Protocol

PROTOCOL_HELP = """\
Write a recording protocol: a timed sequence of prompts to follow while
recording a training take (a neutral face, then each expression or action,
each prompted --repetitions times with a neutral rest after it). In DIR:

  protocol.json  the timeline (docs/formats.md), for facemap build
  sheet.html     a printable sheet: how to record, the timeline, every
  sheet.png      window's time, prompt and instruction (the PNG is the same)
  prompts.webm   the prompt video to play beside the camera (VP8 WebM): the
                 prompt in large letters, a green flash when a window opens,
                 a bar and the seconds left, what comes next

The default prompts Table 1's three expressions (happiness, sadness,
disgust; the paper's training videos, §2), its four one-brow actions, the
jaw and both eyes closed: about 1 min 42 s. --prompts chooses others: names
of actions, of expressions (yours too, with --actions FILE) or eyes_closed.
--from P.json writes the sheet and video of an existing protocol file.
docs/recording.md says how to record.
"""

OUTPUTS = ("protocol.json", "sheet.html", "sheet.png", "prompts.webm")


def register(subparsers: Any) -> None:
    """Add the ``protocol`` command to an argparse subparsers object."""
    from ..annotate.prompt_video import DEFAULT_FPS, DEFAULT_SIZE
    from ..annotate.protocol import (
        DEFAULT_HOLD_S,
        DEFAULT_LEAD_IN_S,
        DEFAULT_PROMPTS,
        DEFAULT_REPETITIONS,
        DEFAULT_REST_S,
    )

    p = subparsers.add_parser("protocol", help="a recording protocol: its JSON, a printable sheet, a prompt video",
                              description=PROTOCOL_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    p.add_argument("--from", dest="source", metavar="P.json",
                   help="an existing protocol file to write the sheet and video of (no other prompt options)")
    p.add_argument("--prompts", metavar="LIST",
                   help="comma-separated prompts, in order: actions, expressions, eyes_closed (default: "
                        + ", ".join(DEFAULT_PROMPTS) + ")")
    p.add_argument("--actions", metavar="FILE", help="your actions file: its actions and expressions may be prompted")
    p.add_argument("--hold", type=float, metavar="S", help=f"seconds each prompt is held (default {DEFAULT_HOLD_S:g})")
    p.add_argument("--rest", type=float, metavar="S",
                   help=f"seconds of neutral after each prompt (default {DEFAULT_REST_S:g})")
    p.add_argument("--lead-in", type=float, metavar="S",
                   help=f"seconds of neutral before the first prompt (default {DEFAULT_LEAD_IN_S:g})")
    p.add_argument("--repetitions", type=int, metavar="N",
                   help=f"takes of each prompt (default {DEFAULT_REPETITIONS})")
    p.add_argument("--name", help="the protocol's name (default: default)")
    p.add_argument("--no-video", action="store_true", help="write the JSON and the sheet only")
    p.add_argument("--video-size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}", metavar="WxH",
                   help=f"the prompt video's frame size (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]})")
    p.add_argument("--video-fps", type=float, default=DEFAULT_FPS, metavar="F",
                   help=f"the prompt video's frame rate (default {DEFAULT_FPS:g})")
    common.add_force(p)
    p.set_defaults(func=cmd_protocol)


def _positive(name: str, value: float | None, zero_ok: bool = False) -> None:
    if value is not None and not (value >= 0 if zero_ok else value > 0):
        raise FaceMapError(f"{name} must be {'0 or more' if zero_ok else 'more than 0'}, got {value:g}")


def _make(args: argparse.Namespace) -> Protocol:
    from ..actions import ActionSet, read_actions_file
    from ..annotate import protocol as ap
    from ..io.protocol import read_protocol

    given = {"--prompts": args.prompts, "--actions": args.actions, "--hold": args.hold, "--rest": args.rest,
             "--lead-in": args.lead_in, "--repetitions": args.repetitions, "--name": args.name}
    if args.source:
        used = [k for k, v in given.items() if v is not None]
        if used:
            raise FaceMapError(f"--from takes the protocol as it is; leave out {', '.join(used)}")
        return read_protocol(args.source)
    _positive("--hold", args.hold)
    _positive("--rest", args.rest)
    _positive("--lead-in", args.lead_in, zero_ok=True)
    if args.repetitions is not None and args.repetitions < 1:
        raise FaceMapError(f"--repetitions must be at least 1, got {args.repetitions}")
    if args.name is not None and not args.name.strip():
        raise FaceMapError("--name must not be empty")
    user = read_actions_file(args.actions) if args.actions else ActionSet(())
    prompts = None
    if args.prompts is not None:
        prompts = [p.strip() for p in args.prompts.split(",") if p.strip()]
        if not prompts:
            raise FaceMapError("--prompts names no prompt")
    try:
        return ap.default_protocol(
            prompts, user_actions=user,
            hold_s=args.hold if args.hold is not None else ap.DEFAULT_HOLD_S,
            rest_s=args.rest if args.rest is not None else ap.DEFAULT_REST_S,
            lead_in_s=args.lead_in if args.lead_in is not None else ap.DEFAULT_LEAD_IN_S,
            repetitions=args.repetitions if args.repetitions is not None else ap.DEFAULT_REPETITIONS,
            name=args.name.strip() if args.name else "default")
    except FaceMapError as e:
        raise FaceMapError(f"--prompts: {e.message}" if e.message.startswith("unknown prompt") else e.message,
                           e.path) from None


def cmd_protocol(args: argparse.Namespace) -> int:
    from ..annotate.prompt_sheet import summary, write_sheet
    from ..annotate.prompt_video import write_prompt_video
    from ..io.files import ensure_dir
    from ..io.protocol import write_protocol

    size = common.parse_size(args.video_size, "--video-size", "1280x720", (320, 180))  # big enough to read
    if not 1 <= args.video_fps <= 60:
        raise FaceMapError(f"--video-fps must be between 1 and 60, got {args.video_fps:g}")
    protocol = _make(args)
    out = Path(args.output)
    names = [n for n in OUTPUTS if not (args.no_video and n.endswith(".webm"))]
    same = args.source and (out / "protocol.json").resolve() == Path(args.source).resolve()
    if same:
        names.remove("protocol.json")
    common.check_outputs(args.force, folders={out: names})
    ensure_dir(out)
    written = []
    if not args.no_video:  # the long part first: interrupted, it leaves nothing behind
        written.append(write_prompt_video(protocol, out / "prompts.webm", size, args.video_fps))
    if not same:
        written.append(write_protocol(out / "protocol.json", protocol))
    written += list(write_sheet(protocol, out / "sheet.html", out / "sheet.png",
                                None if args.no_video else "prompts.webm"))
    print(f"protocol {protocol.name!r}: {summary(protocol)}")
    for p in written:
        print(f"  {p}")
    return 0
