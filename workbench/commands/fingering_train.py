"""`pianocg fingering-train PIG... -o TABLE.toml [--prior-strength K] [--ergonomic W] [--epochs N]`"""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("fingering-train",
                       help="learn a fingering cost table from fingered PIG files")
    p.add_argument("pigs", nargs="+", metavar="PIG",
                   help="PIG files with fingers (finger 0 = none written; such notes are skipped)")
    p.add_argument("-o", "--output", required=True, metavar="TABLE.toml",
                   help="the learned table, for `pianocg fingering --cost-table`")
    p.add_argument("--prior-strength", type=float, default=None, metavar="K",
                   help="pseudo-counts of the ergonomic prior per context (default: the "
                        "built-in model's)")
    p.add_argument("--ergonomic", type=float, default=None, metavar="W",
                   help="weight of the ergonomic costs beside the learned ones (default: "
                        "the built-in model's)")
    p.add_argument("--epochs", type=int, default=None, metavar="N",
                   help="perceptron passes over the densely fingered files (0 = counts "
                        "only; default: the built-in model's)")
    p.add_argument("--credit", action="append", metavar="TEXT",
                   help="a line of credits/licence written at the top of the table (repeatable)")
    p.add_argument("--report", metavar="R.json")
    return p


def run(args) -> int:
    from ..stages import registry

    registry().get("fingering")
    from pianocg_plugins.fingering.train_cli import run_train  # the stage owns its files

    return run_train(args)
