"""`pianocg snapshot SESSION -o DIR`: render the main window and each view to PNG, headless."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("snapshot", help="render the app's main window and each view to PNG")
    p.add_argument("session")
    p.add_argument("-o", "--output", required=True, metavar="DIR")
    p.add_argument("--time", type=float, default=None, help="timeline position in seconds")
    p.add_argument("--workspace", default=None, choices=("labelling", "onsets", "motion"),
                   help="arrange the window for one job first (default: every view at once)")
    return p


def run(args) -> int:
    from ..app.snapshot import snapshot

    return snapshot(args.session, args.output, args.time, workspace=args.workspace)
