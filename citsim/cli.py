"""The ``citsim`` command line: one subcommand per module in ``citsim.commands``."""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> module; each module defines ``register(parser)`` and ``main(args) -> int``.
COMMANDS = {
    "scenarios": "citsim.commands.scenarios",
    "run": "citsim.commands.run",
    "collect": "citsim.commands.collect",
    "train": "citsim.commands.train",
    "eval": "citsim.commands.eval",
    "convert": "citsim.commands.convert",
    "view": "citsim.commands.view",
    "bench": "citsim.commands.bench",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="citsim", description=__doc__.splitlines()[0].strip('"'))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        sub_parser = sub.add_parser(name, help=module.__doc__.splitlines()[0], description=module.__doc__)
        module.register(sub_parser)
        sub_parser.set_defaults(handler=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        print("interrupted; finished results were kept", file=sys.stderr)
        return 130
    except ValueError as err:  # bad input: scenario, dataset, config, checkpoint
        print(f"citsim {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
