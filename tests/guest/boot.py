"""The test guest: Debian's kernel, which has SocketCAN as modules, booted by QEMU on a
busybox initramfs, with this machine's root filesystem as its own (read-only, over 9p), so
that the project, its venv and can-utils run there unchanged on a real ``vcan0``.

- The kernel and the modules the guest needs come from Debian's ``linux-image-amd64``
  (``apt-get download``, unpacked with ``dpkg -x``, never installed), cached under
  ``$RBS_CACHE_DIR/guest``; ``depmod -b`` gives the order to load them in.
- The initramfs is built here: busybox (static), those modules and ``init`` beside this
  file, in a cpio archive written by `write_cpio`.
- A second 9p share, writable, is a fresh folder of the host: it carries the job in (a shell
  script, run in a chroot of the host's root), and its output and exit status back.

QEMU emulates the CPU (TCG, ``-cpu max``: the default model lacks instructions numpy's
wheels use). KVM is not used: with it the guest hangs once the kernel is decompressed, on
the 2-core machines CI runs on. Emulated, every Python start-up takes seconds: keep the
guest's work small.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from cosim.paths import cache_dir

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
KERNEL_PACKAGE = "linux-image-amd64"
#: What the guest loads, the modules these depend on first (``depmod`` finds them).
MODULES = ("virtio_pci", "9pnet_virtio", "9p", "vcan", "can-raw")
#: Inside the guest: a tmpfs, its one writable folder (see ``init``), the writable share in it.
GUEST_TMP = "/dev/shm"
GUEST_SHARE = f"{GUEST_TMP}/share"
GUEST_CACHE = f"{GUEST_TMP}/rbs-cache"
MEMORY = "3G"
#: The host's root as the guest sees it: read-only; files of every device under it told apart
HOST_ROOT = "security_model=passthrough,readonly=on,multidevs=remap"
CPUS = 2
#: The scenarios of the guest's tests, whose nominal runs (the monitor's thresholds) are
#: made on the host.
SCENARIOS = ("profile1", "profile2")
#: Runs of the guest's tests with ``rbs run --monitor`` beside the one-second check runs: the
#: external BCU's on vcan0 (tests/test_vcan.py), whose thresholds are its length's and its
#: bus's (socketcan: the ideal bus in the process).
MONITORED = (("profile2", ("--duration", "2.2", "--bitrate", "none")),)


class GuestError(Exception):
    """The guest cannot be prepared or booted (one line saying why)."""


def missing_tools() -> list[str]:
    """The programs the guest needs that this machine lacks (none: it can boot)."""
    needed = ["qemu-system-x86_64", "busybox"]
    if not cached_kernels():
        needed += ["apt-get", "apt-cache", "dpkg-deb", "depmod"]
    missing = [tool for tool in needed if not shutil.which(tool, path=_sbin_path())]
    if "busybox" not in missing and not _static(shutil.which("busybox", path=_sbin_path())):
        missing.append("busybox (static: busybox-static)")
    return missing


def _sbin_path() -> str:
    return os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])


def _tool(name: str) -> str:
    path = shutil.which(name, path=_sbin_path())
    if path is None:
        raise GuestError(f"{name} is not installed")
    return path


def _static(path: str | None) -> bool:
    """Whether an ELF executable has no interpreter (is statically linked)."""
    if path is None:
        return False
    head = Path(path).read_bytes()[:4096]
    return head[:4] == b"\x7fELF" and b"/ld-linux" not in head and b"ld-musl" not in head


@dataclass(frozen=True)
class Kernel:
    """A kernel unpacked into the cache: ``vmlinuz``, and ``modules/`` with the ``.ko`` files
    the guest loads and ``order``, their names in loading order."""

    folder: Path

    @property
    def image(self) -> Path:
        return self.folder / "vmlinuz"

    @property
    def modules(self) -> Path:
        return self.folder / "modules"

    @property
    def version(self) -> str:
        return self.folder.name.removeprefix("linux-")


def cached_kernels() -> list[Kernel]:
    folder = cache_dir() / "guest"
    found = [
        Kernel(p) for p in sorted(folder.glob("linux-*")) if (p / "modules" / "order").exists()
    ]
    return found


def kernel(log=sys.stderr) -> Kernel:
    """The guest's kernel: Debian's current one, from the cache, unpacked there first if it
    is not yet; without apt, the newest one cached."""
    package = _kernel_package() if shutil.which("apt-cache") else None
    if package is None:
        cached = cached_kernels()
        if not cached:
            raise GuestError(f"no kernel cached and no apt to download {KERNEL_PACKAGE}")
        return cached[-1]
    target = cache_dir() / "guest" / package.replace("linux-image-", "linux-")
    if not (target / "modules" / "order").exists():
        print(f"guest: downloading {package}", file=log, flush=True)
        _unpack(package, target)
    return Kernel(target)


def _kernel_package() -> str | None:
    """The versioned package ``linux-image-amd64`` depends on, e.g. linux-image-6.1.0-58-amd64."""
    out = subprocess.run(
        ["apt-cache", "depends", KERNEL_PACKAGE], capture_output=True, text=True, check=False
    )
    for line in out.stdout.splitlines():
        what, _, name = line.strip().partition(": ")
        if what == "Depends" and name.startswith("linux-image-"):
            return name
    return None


def _unpack(package: str, target: Path) -> None:
    """Downloads the kernel package, unpacks it aside and keeps the image and the modules the
    guest needs."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="kernel-", dir=target.parent) as tmp:
        work = Path(tmp)
        _check(
            [_tool("apt-get"), "download", "-q", "-o", "APT::Sandbox::User=root", package],
            cwd=work,
        )
        deb = next(work.glob("*.deb"))
        tree = work / "tree"
        _check([_tool("dpkg-deb"), "-x", str(deb), str(tree)])
        deb.unlink()
        versions = [p.name for p in (tree / "lib" / "modules").iterdir()]
        if len(versions) != 1:
            raise GuestError(f"{package} holds modules of {versions}, not of one kernel")
        version = versions[0]
        _check([_tool("depmod"), "-b", str(tree), version])
        base = tree / "lib" / "modules" / version
        order = load_order(base / "modules.dep", MODULES)
        keep = work / "keep"
        (keep / "modules").mkdir(parents=True)
        for name, path in order:
            shutil.copy(base / path, keep / "modules" / f"{name}.ko")
        (keep / "modules" / "order").write_text("\n".join(name for name, _ in order) + "\n")
        shutil.copy(tree / "boot" / f"vmlinuz-{version}", keep / "vmlinuz")
        keep.rename(target)


def load_order(modules_dep: Path, wanted: tuple[str, ...]) -> list[tuple[str, str]]:
    """The modules ``wanted`` and those they depend on, each after its dependencies, as
    (name, path in the tree) pairs; the names are as insmod reports them (``can-raw``)."""
    deps: dict[str, list[str]] = {}
    for line in modules_dep.read_text().splitlines():
        module, _, needs = line.partition(":")
        deps[module] = needs.split()

    def name(path: str) -> str:
        return Path(path).name.removesuffix(".ko")

    by_name = {name(path): path for path in deps}
    order: list[str] = []

    def visit(path: str) -> None:
        for dep in reversed(deps[path]):  # modules.dep lists the last to load first
            visit(dep)
        if path not in order:
            order.append(path)

    for module in wanted:
        if module not in by_name:
            raise GuestError(f"the kernel has no module {module}")
        visit(by_name[module])
    return [(name(path), path) for path in order]


# -- the initramfs ----------------------------------------------------------------------------


def write_cpio(path: Path, entries: list[tuple[str, int, bytes, int]]) -> None:
    """A cpio archive in the kernel's "newc" format: (name, mode, data, rdev) entries, rdev a
    device's (major << 8 | minor) for a device node."""
    out = bytearray()

    def pad() -> None:
        out.extend(b"\0" * (-len(out) % 4))

    for ino, (name, mode, data, rdev) in enumerate([*entries, ("TRAILER!!!", 0, b"", 0)], 1):
        encoded = name.encode() + b"\0"
        fields = [ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev >> 8, rdev & 0xFF, len(encoded), 0]
        out.extend(b"070701" + "".join(f"{f:08X}" for f in fields).encode() + encoded)
        pad()
        out.extend(data)
        pad()
    path.write_bytes(bytes(out))


def initramfs(k: Kernel) -> Path:
    """The guest's initramfs for kernel ``k``, built into the cache unless an equal one is
    there (its name holds the hash of what went in)."""
    busybox = Path(_tool("busybox")).read_bytes()
    init = (HERE / "init").read_bytes()
    modules = [(p.name, p.read_bytes()) for p in sorted(k.modules.iterdir())]
    digest = hashlib.sha256(busybox + init + b"".join(n.encode() + d for n, d in modules))
    path = k.folder / f"initramfs-{digest.hexdigest()[:16]}.cpio"
    if path.exists():
        return path
    directory, executable, regular, char = 0o040755, 0o100755, 0o100644, 0o020600
    entries = [
        ("bin", directory, b"", 0),
        ("bin/busybox", executable, busybox, 0),
        ("dev", directory, b"", 0),
        ("dev/console", char, b"", 5 << 8 | 1),
        ("init", executable, init, 0),
        ("modules", directory, b"", 0),
        *((f"modules/{n}", regular, d, 0) for n, d in modules),
    ]
    part = path.with_suffix(".part")
    write_cpio(part, entries)
    part.rename(path)
    for old in k.folder.glob("initramfs-*.cpio"):
        if old != path:
            old.unlink(missing_ok=True)
    return path


# -- booting ----------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What a job in the guest left: its exit status (None if the guest never said: it
    crashed or was stopped), the console output, the share folder, and the times taken."""

    status: int | None
    console: str
    share: Path
    boot_seconds: float | None
    wall_seconds: float


def job_script(command: list[str], cwd: Path, env: dict[str, str]) -> str:
    """The shell script the guest's init runs in its chroot of the host's root: a copy of
    the host's cache on the guest's tmpfs, then ``command`` in ``cwd``."""
    lines = ["set -e", "echo 'guest: up'"]
    lines += [f"export {k}={shlex.quote(v)}" for k, v in sorted(env.items())]
    source = cache_dir()
    lines.append(f'mkdir -p {GUEST_CACHE} "$HOME"')
    if source.is_dir():
        for entry in sorted(source.iterdir()):
            if entry.name != "guest":  # the kernels and initramfs images
                lines.append(f"cp -a {shlex.quote(str(entry))} {GUEST_CACHE}/")
    lines.append(f"cd {shlex.quote(str(cwd))}")
    lines.append(f"exec {shlex.join(command)}")
    return "\n".join(lines) + "\n"


def prepare_cache(python: str, scratch: Path) -> None:
    """What the guest's runs need, made on the host where it is fast: the plant FMU and the
    bus monitor's learned thresholds, both into the cache the guest copies (the README's
    one-second check run, with ``python``, the project's interpreter, on each scenario the
    guest's tests run)."""
    runs = [*((s, ("--duration", "1")) for s in SCENARIOS), *MONITORED]
    for i, (scenario, args) in enumerate(runs):
        _check_run(python, scenario, args, scratch / f"check-{i}-{scenario}")


def _check_run(python: str, scenario: str, args, out: Path) -> None:
    argv = [python, "-m", "cosim.cli", "run", scenario, *args, "--monitor"]
    argv += ["--out", str(out)]
    done = subprocess.run(argv, capture_output=True, text=True, check=False)
    shutil.rmtree(out, ignore_errors=True)
    if done.returncode:
        last = (done.stderr.strip().splitlines() or ["failed"])[-1]
        raise GuestError(f"the check run on the host failed: {last}")


def guest_pytest(python: str, nodeids: list[str], rootdir: Path) -> list[str]:
    """The guest's pytest command line: the tests ``nodeids``, JUnit XML to the share, no
    cache written to the read-only checkout."""
    return [
        python,
        "-m",
        "pytest",
        "-p",
        "no:cacheprovider",
        f"--rootdir={rootdir}",
        f"--junitxml={GUEST_SHARE}/junit.xml",
        f"--basetemp={GUEST_TMP}/pytest",
        "-o",
        "junit_family=xunit1",
        "--color=no",
        "-rA",
        "-s",  # the tests' progress on the console as they go
        *nodeids,
    ]


def guest_env(python: str) -> dict[str, str]:
    """The job's environment: the bin folder of ``python`` first (the venv's ``rbs``), a
    writable home, cache and temp folder on the guest's tmpfs."""
    path = [str(Path(python).parent), "/usr/local/sbin", "/usr/local/bin"]
    path += ["/usr/sbin", "/usr/bin", "/sbin", "/bin"]
    return {
        "PATH": ":".join(path),
        "HOME": f"{GUEST_TMP}/home",
        "TMPDIR": GUEST_TMP,
        "RBS_CACHE_DIR": GUEST_CACHE,
        "RBS_GUEST": "1",  # an emulated CPU: the tests ask a pace it keeps
        "PYTHONDONTWRITEBYTECODE": "1",
        "MPLBACKEND": "Agg",
        "LANG": "C.UTF-8",
    }


def boot(
    command: list[str],
    share: Path,
    python: str = sys.executable,
    timeout: float = 3600.0,
    echo=None,
    log=sys.stderr,
    started=None,
) -> Outcome:
    """Boots the guest, runs ``command`` in the project's folder with the environment of
    `guest_env` (for the interpreter ``python``) and powers it off. ``share`` is the empty
    folder the guest writes back to; the console output goes to ``share/console.log``, and
    line by line to ``echo`` if given; ``started`` is called with the QEMU process."""
    k = kernel(log)
    ramfs = initramfs(k)
    qemu = _tool("qemu-system-x86_64")
    share.mkdir(parents=True, exist_ok=True)
    (share / "job.sh").write_text(job_script(command, ROOT, guest_env(python)))
    argv = [
        qemu,
        "-machine", "q35",
        "-cpu", "max",
        "-smp", str(CPUS),
        "-m", MEMORY,
        "-display", "none",
        "-monitor", "none",
        "-serial", "stdio",
        "-no-reboot",
        "-nic", "none",
        "-kernel", str(k.image),
        "-initrd", str(ramfs),
        # the emulated TSCs look out of step to the kernel, and its fallback, the HPET, makes
        # every clock read an emulated device access: trust the TSC
        "-append", "console=ttyS0 panic=-1 quiet loglevel=3 tsc=reliable clocksource=tsc",
        "-virtfs", f"local,path=/,mount_tag=host,{HOST_ROOT}",
        "-virtfs", f"local,path={share},mount_tag=share,security_model=passthrough",
    ]  # fmt: skip
    start = time.monotonic()
    booted = None
    lines: list[str] = []
    proc = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    if started is not None:
        started(proc)
    try:
        with open(share / "console.log", "w") as console:
            for raw in _lines(proc, start + timeout):
                text = raw.decode(errors="replace").rstrip("\r\n")
                if booted is None and text.startswith("guest: up"):
                    booted = time.monotonic() - start
                lines.append(text)
                console.write(text + "\n")
                console.flush()
                if echo is not None:
                    echo(text)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    status_file = share / "status"
    status = int(status_file.read_text()) if status_file.exists() else None
    return Outcome(status, "\n".join(lines), share, booted, time.monotonic() - start)


def _lines(proc: subprocess.Popen, deadline: float):
    """The guest's console, line by line, until it powers off or ``deadline`` passes."""
    import selectors

    assert proc.stdout is not None
    selector = selectors.DefaultSelector()
    selector.register(proc.stdout, selectors.EVENT_READ)
    pending = b""
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            proc.kill()
            yield b"guest: timed out, killed"
            return
        if not selector.select(min(left, 5.0)):
            continue
        chunk = os.read(proc.stdout.fileno(), 65536)
        if not chunk:
            if pending:
                yield pending
            return
        pending += chunk
        *complete, pending = pending.split(b"\n")
        yield from complete


def _check(argv: list[str], cwd: Path | None = None) -> None:
    out = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, check=False)
    if out.returncode:
        last = (out.stderr.strip() or out.stdout.strip()).splitlines()[-1:] or ["failed"]
        raise GuestError(f"{Path(argv[0]).name}: {last[0]}")
