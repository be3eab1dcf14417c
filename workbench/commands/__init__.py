"""One module per `pianocg` subcommand: `add_parser(subparsers)` and `run(args) -> int`.

The list below is the order `pianocg --help` shows them in (DESIGN §5).
"""

COMMANDS = ["open", "run", "snapshot", "onsets", "fingering", "fingering_train", "model_from", "label",
            "animate", "sync", "synth", "batch", "warmup"]
