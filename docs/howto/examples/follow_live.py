"""How-to: follow a live run (docs/howto/live.md), worked on python-can's udp_multicast (no
SocketCAN needed): a run of nine processes, ``rbs dump`` printing its frames as they come
and ``rbs dump --log`` writing them to a BLF, both on the run's own clock; the log has every
frame of the run's trace. ``python docs/howto/examples/follow_live.py [OUT]``"""

import subprocess
import sys
from pathlib import Path

import can

from scenarios.run import free_port

out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/live")
out.mkdir(parents=True, exist_ok=True)
port = str(free_port())
rbs = [sys.executable, "-m", "cosim.cli"]
bus = ["--bus", "udp_multicast", "--port", port]
log = subprocess.Popen([*rbs, "dump", *bus, "--log", str(out / "dump.blf")])
shown = subprocess.Popen([*rbs, "dump", *bus, "--count", "5"], stdout=subprocess.PIPE, text=True)
run = ["run", "profile1", "--duration", "10", "--realtime", "5", "--trace", "blf"]
subprocess.run([*rbs, *run, *bus, "--out", str(out / "run")], check=True)
print("rbs dump, the first five frames:\n" + shown.communicate(timeout=60)[0])
assert log.wait(timeout=60) == 0
dumped = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.BLFReader(out / "dump.blf")]
traced = [
    (m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.BLFReader(out / "run" / "trace.blf")
]
print(f"rbs dump --log: {len(dumped)} frames; the run's trace: {len(traced)}")
assert dumped == traced
