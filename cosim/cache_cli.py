"""``rbs cache``: what the cache holds (the built FMU and compiled helpers, nominal
references, learned thresholds), and emptying it. Every entry is keyed by what made it, so a
stale one is never used; clearing only frees the space (or starts afresh)."""

from __future__ import annotations

import argparse
import shutil

from cosim.paths import cache_dir


def add_cache_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "cache",
        help="show or empty the cache of built and learned things",
        description="The cache ($RBS_CACHE_DIR, else $XDG_CACHE_HOME/rbs-testbed, else "
        "~/.cache/rbs-testbed) holds the plant FMU and the compiled helpers (native/) built "
        "from their sources, the nominal references of the residual test and the thresholds "
        "learned from nominal runs, each keyed by a hash of everything that made it (sources, "
        "FMU, DBC, drive cycle, settings). `info` lists it; `clear` empties it (everything is "
        "made again when next needed).",
    )
    p.add_argument("action", choices=("info", "clear"), help="info or clear")
    p.set_defaults(func=_cache)


def _cache(args: argparse.Namespace) -> int:
    root = cache_dir()
    kinds = sorted(p for p in root.iterdir() if p.is_dir())
    if args.action == "clear":
        for kind in kinds:
            shutil.rmtree(kind)
        print(f"emptied {root}")
        return 0
    print(f"cache {root}")
    total = 0
    for kind in kinds:
        files = [f for f in kind.rglob("*") if f.is_file()]
        size = sum(f.stat().st_size for f in files)
        total += size
        print(f"  {kind.name + '/':<12} {len(files):>5} file(s) {size / 1e6:>9.2f} MB")
    print(f"  {'in all':<12} {'':>5}         {total / 1e6:>9.2f} MB")
    return 0
