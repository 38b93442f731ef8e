"""Compiled helpers: C sources of the project built once into the cache, as the plant FMU is.

`compiler` finds the C compiler (``$CC``, else cc, gcc or clang) and `identity` names it, for
every build of the project (the plant FMU's too, ``plant/build.py``). `extension` builds a
CPython extension module from C sources of the project and imports it: keyed in the cache by
the sources, the flags and the Python it is for (its file also names the compiler that
built it), so an edited source or another interpreter gives a fresh build and an unchanged
tree reuses it, whichever compiler built it: a start runs no compiler, and a container's
final stage needs none. Builds go to a temporary folder and land by an atomic rename, so
parallel workers may build at once and a killed build leaves nothing half-written.

Every helper is an option, never a need: where no compiler or no Python headers are found,
or ``RBS_PURE_PYTHON`` is set, `extension` returns None and the caller runs its pure-Python
code, which computes the same bits (the tests run both).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import ModuleType

from cosim.errors import BuildError
from cosim.paths import cache_dir

log = logging.getLogger("rbs.native")

#: Flags of every extension build. IEEE arithmetic exactly as Python does it: no fused
#: multiply-add, no fast-math, so that the compiled helpers give the same bits.
EXTENSION_FLAGS = [
    "-std=c99",
    "-O2",
    "-fPIC",
    "-shared",
    "-ffp-contract=off",
    "-fno-fast-math",
    "-fvisibility=hidden",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-Wno-unused-parameter",
    "-Wno-missing-field-initializers",
    "-Wno-cast-function-type",
]
PURE = "RBS_PURE_PYTHON"

_loaded: dict[str, ModuleType | None] = {}


def compiler(cc: str | None = None) -> str:
    """The C compiler to use: ``cc``, else ``$CC``, else the first of cc, gcc, clang found."""
    candidates = (
        [cc] if cc else ([os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"])
    )
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise BuildError(
        f"no C compiler found (tried {', '.join(candidates)}): install gcc or clang, or set CC"
    )


@functools.cache
def identity(cc: str) -> str:
    """The compiler's first line of ``--version``: what a build is keyed by."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        raise BuildError(f"C compiler {cc} does not run: {exc}") from exc
    return out.stdout.splitlines()[0] if out.stdout else cc


def compiler_key(cc: str) -> str:
    """The part of a build's cache key that names its compiler."""
    return hashlib.sha256(identity(cc).encode()).hexdigest()[:8]


def build_library(
    cc: str, flags: list[str], sources: list[Path], target: Path, libraries: list[str] = ()
) -> subprocess.CompletedProcess:
    """``cc flags sources -o target libraries``, made as that one call makes it (each source
    compiled on its own) but the sources compiled side by side, one compiler a core, into
    objects beside ``target``, then linked. Returns the first failed step, else the link."""
    objects = [target.with_name(f"{target.name}.{i}.o") for i in range(len(sources))]
    compile_flags = [f for f in flags if f != "-shared"]

    def one(source: Path, obj: Path) -> subprocess.CompletedProcess:
        command = [cc, *compile_flags, "-c", str(source), "-o", str(obj)]
        return subprocess.run(command, capture_output=True, text=True)

    with ThreadPoolExecutor(max(1, min(len(sources), os.cpu_count() or 1))) as pool:
        done = list(pool.map(one, sources, objects))
    failed = [r for r in done if r.returncode != 0]
    if failed:
        return failed[0]
    command = [cc, *flags, *map(str, objects), "-o", str(target), *libraries]
    return subprocess.run(command, capture_output=True, text=True)


def pure() -> bool:
    """Whether the compiled helpers are switched off (``RBS_PURE_PYTHON`` set, not empty)."""
    return bool(os.environ.get(PURE))


def extension(
    name: str, sources: list[Path], what: str, depends: list[Path] = ()
) -> ModuleType | None:
    """The extension module ``name`` (its init function ``PyInit_<last part of name>``)
    built from the C files ``sources`` (the headers they include: ``depends``), or None
    where it cannot be built here (said once in the log). ``what`` says what it is for, in
    the one line printed before the first build."""
    if name in _loaded:
        return _loaded[name]
    module = None
    if not pure():
        try:
            module = _load(name, _built(name, list(sources), what, list(depends)))
        except (BuildError, ImportError, OSError) as exc:
            log.warning("%s: pure Python instead (%s)", what, str(exc).splitlines()[0])
    _loaded[name] = module
    return module


def _headers() -> Path:
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").exists():
        raise BuildError(f"no Python headers in {include} (a python3-dev package)")
    return include


def _key(files: list[Path]) -> str:
    """The build's key but for its compiler: the sources, the flags and the Python."""
    h = hashlib.sha256()
    for path in files:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(" ".join(EXTENSION_FLAGS).encode() + b"\0")
    h.update(sys.version.encode() + str(sysconfig.get_config_var("EXT_SUFFIX")).encode())
    return h.hexdigest()[:16]


def _built(name: str, sources: list[Path], what: str, depends: list[Path]) -> Path:
    """The built module's file in the cache, building it first if there is none. One built
    of the same sources for the same Python by any compiler will do (so a start looks for
    no compiler, and a container's final stage needs none)."""
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    short = name.rpartition(".")[2]
    folder = cache_dir() / "native"
    key = _key([*sources, *depends])
    built = sorted(folder.glob(f"{short}-{key}-*{suffix}"))
    if built:
        return built[0]
    cc = compiler()
    target = folder / f"{short}-{key}-{compiler_key(cc)}{suffix}"
    include = _headers()
    print(f"rbs: building {what} from its C sources (once, a few seconds)", file=sys.stderr)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rbs-native-", dir=folder) as tmp:
        staged = Path(tmp) / target.name
        result = build_library(cc, [*EXTENSION_FLAGS, f"-I{include}"], sources, staged)
        if result.returncode != 0:
            errors = [line for line in result.stderr.splitlines() if "error" in line]
            first = errors[0] if errors else result.stderr.strip()[:200]
            raise BuildError(f"compiling {what} failed: {first}")
        os.replace(staged, target)
    return target


def _load(name: str, path: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module
