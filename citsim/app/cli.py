"""The ``citsim`` command line: one subcommand per module in ``citsim.app.commands``.

Every expected failure (bad input, a full disk, an output another citsim
holds) ends as one line, ``citsim COMMAND: error: FILE OR OPTION: what is
wrong and what to do``, and a non-zero exit; ``citsim --debug COMMAND``
shows the traceback instead.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import sys

# name -> module; each module defines ``register(parser)`` and ``main(args) -> int``.
COMMANDS = {
    "scenarios": "citsim.app.commands.scenarios",
    "run": "citsim.app.commands.run",
    "collect": "citsim.app.commands.collect",
    "train": "citsim.app.commands.train",
    "eval": "citsim.app.commands.eval",
    "compare": "citsim.app.commands.compare",
    "convert": "citsim.app.commands.convert",
    "view": "citsim.app.commands.view",
    "bench": "citsim.app.commands.bench",
}

# what to do about an OSError, by errno
OS_ADVICE = {
    errno.ENOSPC: "the disk is full; free space and run the same command again (finished work is kept)",
    errno.EDQUOT: "the disk quota is exceeded; free space and run the same command again (finished work is kept)",
    errno.EACCES: "permission denied; choose another output or fix the permissions",
    errno.EPERM: "permission denied; choose another output or fix the permissions",
    errno.EROFS: "the file system is read-only; choose another output",
    errno.ENOENT: "no such file or folder",
    errno.EEXIST: "already exists and is in the way; remove it or choose another output",
    errno.EISDIR: "is a folder where a file was expected; choose another output",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="citsim", description=__doc__.splitlines()[0].strip('"'))
    parser.add_argument("--debug", action="store_true", help="show the Python traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        summary = module.__doc__.splitlines()[0].replace("%", "%%")  # argparse %-formats help, not descriptions
        sub_parser = sub.add_parser(name, help=summary, description=module.__doc__)
        module.register(sub_parser)
        sub_parser.set_defaults(handler=module.main)
    return parser


def describe(err: BaseException) -> str:
    """The error line's text after ``error: ``: the file or option, what is wrong, what to do."""
    if isinstance(err, OSError):
        what = OS_ADVICE.get(err.errno) or err.strerror or str(err)
        return what if err.filename is None else f"{err.filename}: {what}"
    if isinstance(err, ValueError):  # bad input: scenario, dataset, config, checkpoint, option, busy output
        return str(err)
    return (f"internal error ({type(err).__name__}: {err}); please report it with the output of "
            f"`citsim --debug ...`")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        print(f"citsim {args.command}: interrupted; finished outputs were kept (train and bench resume with the "
              f"same command)", file=sys.stderr)
        return 130
    except Exception as err:
        if args.debug:
            raise
        print(f"citsim {args.command}: error: {describe(err)}", file=sys.stderr)
        return 2 if isinstance(err, ValueError) else 1


if __name__ == "__main__":
    sys.exit(main())
