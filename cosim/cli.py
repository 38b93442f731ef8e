"""The ``rbs`` command line. Sub-commands come from the ``rbs.commands`` entry-point group:
each entry point names a function that adds its parser to the sub-parsers, so that cosim
knows none of the packages that provide them. A command's module is imported only when that
command runs (``rbs --help`` imports them all, for their help lines), as python-can imports
an interface's module only when a bus of it is opened."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from importlib.metadata import EntryPoint, entry_points

from cosim import __version__
from cosim.errors import RbsError
from cosim.memory import keep_freed_memory


def from_env(variable: str, fallback=None):
    """An option's default from the environment variable (as the option would be written),
    else ``fallback``: containers choose the scenario, the faults, the bus and the pace this
    way. An empty variable counts as unset."""
    return os.environ.get(variable) or fallback


def commands() -> dict[str, EntryPoint]:
    """The registered sub-commands by name, none of them imported yet."""
    return {ep.name: ep for ep in entry_points(group="rbs.commands")}


def _chosen(argv: list[str], known: dict[str, EntryPoint]) -> str | None:
    """The sub-command ``argv`` names, if it names one (the first word not an option)."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in known else None
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser, with every sub-command's parser, or only the one ``argv`` names."""
    parser = argparse.ArgumentParser(
        prog="rbs",
        description="rbs-testbed: a virtual-CAN co-simulation testbed for fault detection and "
        "diagnosis in the regenerative braking system of a hybrid electric vehicle.",
    )
    parser.add_argument("--version", action="version", version=f"rbs-testbed {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log details (FMU messages)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    known = commands()
    chosen = _chosen(sys.argv[1:] if argv is None else argv, known)
    for name in sorted(known) if chosen is None else [chosen]:
        known[name].load()(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    # SIGTERM ends a command as Ctrl-C does, so that it cleans up (a scheduler stops its
    # node processes, partial files go); a node process sets its own handler
    signal.signal(signal.SIGTERM, _interrupt)
    keep_freed_memory()  # the numeric work's arrays reused, not faulted in anew (here, workers)
    try:
        return int(args.func(args) or 0)
    except RbsError as exc:
        print(f"rbs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rbs {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`rbs dump | head`): not an error
        sys.stderr.close()
        return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
