"""Builds the plant FMU from its C sources, once, and caches it.

The cache key is a hash of every source file, of this build recipe and of the compiler's
identity, so an edited source or another compiler gives a fresh build and an unchanged tree
reuses the cached ``.fmu``. A machine with no C compiler (a container's final stage) uses a
cached FMU of the same sources built by any compiler. Builds go to a temporary folder and
land by an atomic rename: parallel workers may build at once, and a killed build leaves
nothing half-written.
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy

from cosim import __version__
from cosim.errors import BuildError
from cosim.files import atomic_write
from cosim.native import build_library, compiler_key
from cosim.native import compiler as find_compiler
from cosim.paths import cache_dir
from plant import model_description

FMU_DIR = Path(__file__).parent / "fmu"
GENERIC_DIR = FMU_DIR / "src"
MODEL_DIR = FMU_DIR / "powertrain"
FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"

CFLAGS = [
    "-std=c99",
    "-O2",
    "-fPIC",
    "-fvisibility=hidden",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Werror",
]
#: A fixed timestamp for the archive members, so that equal inputs give an equal file.
ZIP_DATE = (2014, 10, 13, 0, 0, 0)


def sources() -> list[Path]:
    """Every C source and header of the FMU: the FMI layer, then the model."""
    files = [
        p for d in (GENERIC_DIR, MODEL_DIR) for p in sorted(d.iterdir()) if p.suffix in (".c", ".h")
    ]
    names = [p.name for p in files]
    duplicates = {n for n in names if names.count(n) > 1}
    if duplicates:  # sources/ in the FMU is flat
        raise BuildError(
            f"source names must be unique across {GENERIC_DIR} and {MODEL_DIR}: {duplicates}"
        )
    return files


def platform_folder() -> tuple[str, str]:
    """FMI 2.0 binaries folder and shared-library suffix for this machine."""
    bits = "64" if sys.maxsize > 2**32 else "32"
    system = platform.system()
    if system == "Linux":
        return f"linux{bits}", ".so"
    if system == "Darwin":
        return f"darwin{bits}", ".dylib"
    raise BuildError(f"building the FMU on {system} is not supported (Linux and macOS are)")


def sources_key() -> str:
    """Hash of the sources and the build recipe."""
    h = hashlib.sha256()
    recipe = [Path(__file__), Path(model_description.__file__)]
    for path in [*sources(), *recipe, *sorted(FMI_HEADERS.glob("fmi2*.h"))]:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(" ".join(CFLAGS).encode() + __version__.encode())
    return h.hexdigest()[:16]


def cache_key(compiler: str) -> str:
    """Hash of the sources and the build recipe, then of the compiler."""
    return f"{sources_key()}-{compiler_key(compiler)}"


def fmu_path(cache: Path | None = None, cc: str | None = None, rebuild: bool = False) -> Path:
    """Path of the built plant FMU, building it first when the cache has none for these
    sources and this compiler. With no compiler named (``cc``, ``$CC``) nor found, a cached
    FMU of these sources built by another compiler will do."""
    identifier, _, _ = model_description.read_config(MODEL_DIR / "config.h")
    folder = (cache or cache_dir()) / "fmu"
    try:
        compiler = find_compiler(cc)
    except BuildError:
        if cc or os.environ.get("CC") or rebuild:
            raise
        built = [p for p in sorted(folder.glob(f"{identifier}-{sources_key()}-*.fmu")) if whole(p)]
        if not built:
            raise
        return built[0]
    target = folder / f"{identifier}-{cache_key(compiler)}.fmu"
    if rebuild or not target.exists() or not whole(target):
        folder.mkdir(parents=True, exist_ok=True)
        c_files = sum(p.suffix == ".c" for p in sources())
        print(
            f"rbs: building the plant FMU from its {c_files} C sources with {compiler} (once, "
            "a few seconds): cached for next time",
            file=sys.stderr,
            flush=True,
        )
        build(target, compiler)
    return target


def whole(fmu: Path) -> bool:
    """Whether a cached FMU is a whole archive (a truncated or damaged one is built anew)."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return zf.testzip() is None
    except (OSError, zipfile.BadZipFile):
        return False


def build(target: Path, compiler: str) -> None:
    """Compiles the FMU and writes it to ``target`` atomically."""
    identifier, guid, variables = model_description.read_config(MODEL_DIR / "config.h")
    files = sources()
    c_files = [p.name for p in files if p.suffix == ".c"]
    xml = model_description.render(identifier, guid, variables, c_files, __version__)
    binaries, suffix = platform_folder()
    with tempfile.TemporaryDirectory(prefix="rbs-fmu-") as tmp:
        library = Path(tmp) / f"{identifier}{suffix}"
        flags = ["-shared", *CFLAGS, f"-I{GENERIC_DIR}", f"-I{MODEL_DIR}", f"-I{FMI_HEADERS}"]
        c_sources = [p for p in files if p.suffix == ".c"]
        result = build_library(compiler, flags, c_sources, library, ["-lm"])
        if result.returncode != 0:
            raise BuildError(
                f"compiling the plant FMU failed:\n{' '.join(result.args)}\n{result.stderr}"
            )
        staged = Path(tmp) / "staged.fmu"
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as zf:
            _add(zf, "modelDescription.xml", xml.encode())
            _add(zf, f"binaries/{binaries}/{identifier}{suffix}", library.read_bytes())
            for path in files:
                _add(zf, f"sources/{path.name}", path.read_bytes())
        with atomic_write(target, "wb") as out:
            out.write(staged.read_bytes())


def _add(zf: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    zf.writestr(info, data)
