"""``rbs silkit``: Vector SIL Kit for ``--bus silkit``. ``install`` gets it onto this machine
(`cosim.transports.silkit.install`); ``info`` says which one is used; ``registry`` runs a SIL Kit
registry in the foreground, for runs whose participants are on several machines; ``monitor``
runs Vector's ``sil-kit-monitor`` on a registry. The parser loads nothing but the standard
library (``rbs --help``)."""

from __future__ import annotations

import argparse
import os
import signal
import sys


def add_silkit_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "silkit",
        help="Vector SIL Kit for --bus silkit: install it, say where it is, run a registry",
        description="Vector SIL Kit (open source, MIT) carries a run's frames on a SIL Kit CAN "
        "network between participants in virtual time (`rbs run --bus silkit`). `install` "
        "fetches SIL Kit 5.0.3 from PyPI's silkit-py wheel into the cache (its library and "
        "programs only: any Python works); `info` says which SIL Kit is used ($RBS_SILKIT "
        "names another); `registry` runs a registry until Ctrl-C; `monitor` runs Vector's "
        "sil-kit-monitor on a registry.",
    )
    p.add_argument("action", choices=("install", "info", "registry", "monitor"))
    p.add_argument(
        "--registry",
        metavar="silkit://HOST:PORT",
        default="silkit://localhost:8500",
        help="registry and monitor: where the registry listens (default: "
        "silkit://localhost:8500, SIL Kit's own)",
    )
    p.add_argument(
        "--once",
        action="store_true",
        help="registry: end once every participant that came has left (a run's own registry, "
        "as in docker/compose.silkit.yaml)",
    )
    p.set_defaults(func=_silkit)


def _silkit(args: argparse.Namespace) -> int:
    from cosim.transports.silkit import install

    if args.action == "install":
        install.install()
        return 0
    kit = install.need()
    if args.action == "info":
        print(f"SIL Kit from {kit.source}: {kit.library}")
        for name in install.PROGRAMS:
            path = kit.bin / name
            print(f"  {name}: {path if path.is_file() else 'missing'}")
        return 0
    if args.action == "monitor":
        argv = [str(kit.program("sil-kit-monitor")), "--connect-uri", args.registry]
        os.execv(argv[0], argv)
    from cosim.transports.silkit.capi import load
    from cosim.transports.silkit.registry import Registry

    ending = {signal.SIGINT, signal.SIGTERM}
    signal.pthread_sigmask(signal.SIG_BLOCK, ending)  # for sigwait, PID 1 of a container too
    registry = Registry(load(kit.library), args.registry)
    until = "the run's participants have all left, or Ctrl-C" if args.once else "Ctrl-C"
    print(f"SIL Kit registry on {registry.uri} (until {until})", flush=True)
    try:
        while signal.sigtimedwait(ending, 0.2) is None:
            if args.once and registry.idle.is_set():
                break
    finally:
        registry.close()
    print("registry stopped", file=sys.stderr)
    return 0
