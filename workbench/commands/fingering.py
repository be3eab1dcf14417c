"""`pianocg fingering SCORE... -o OUT [--tempo BPM] [--dynamic pp..ff] [--keep-given] [--model M] [--cost-table T] [--report R.json]`"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("fingering", help="choose the fingering of scores by dynamic programming")
    p.add_argument("scores", nargs="+", metavar="SCORE",
                   help="MusicXML (.musicxml .xml .mxl), MIDI (.mid) or PIG text (.txt)")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="a .txt (PIG) or .musicxml file for one score; a folder for several")
    p.add_argument("--tempo", type=float, default=None, metavar="BPM",
                   help="tempo in quarter notes per minute (default: the score's)")
    p.add_argument("--dynamic", default=None, choices=["pp", "p", "mp", "mf", "f", "ff"],
                   help="loudness for the cost model (default: the score's dynamics)")
    p.add_argument("--keep-given", action="store_true",
                   help="treat fingers given in the input (PIG finger column) as constraints")
    p.add_argument("--model", default=None, choices=["learned", "ergonomic"],
                   help="cost model: learned from fingered editions (default) or the hand-set "
                        "ergonomic rules")
    p.add_argument("--cost-table", metavar="T", default=None,
                   help="learned table (fingering-train), measured cost table (CSV, or TOML "
                        "[[cost]]) or TOML [weights]")
    p.add_argument("--report", metavar="R.json")
    return p


def run(args) -> int:
    from ..stages import registry

    registry().get("fingering")
    from pianocg_plugins.fingering.cli import run_cli  # the stage owns its file handling

    return run_cli(args)
