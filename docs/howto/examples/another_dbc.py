"""How-to: bring another DBC (docs/howto/dbc.md), worked: the testbed's DBC with every
frame ID moved up by 0x100 and every message's signals laid out afresh (cantools writes it),
then a run on it against a run on the testbed's own: the same signals.
``python docs/howto/examples/another_dbc.py [OUT]``"""

import subprocess
import sys
from pathlib import Path

import cantools
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[3]
out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/another-dbc")
out.mkdir(parents=True, exist_ok=True)

db = cantools.database.load_file(ROOT / "dbc" / "rbs.dbc")
for message in db.messages:
    message.frame_id += 0x100  # the same messages, on other IDs (the same order)
mine = out / "moved.dbc"
cantools.database.dump_file(db, mine)
lowest = min(m.frame_id for m in db.messages)
print(f"wrote {mine}: {len(db.messages)} messages, IDs from 0x{lowest:X}")

rbs = [
    sys.executable,
    "-m",
    "cosim.cli",
    "run",
    "profile1",
    "--duration",
    "30",
    "--bitrate",
    "none",
]
subprocess.run([*rbs, "--dbc", str(mine), "--out", str(out / "moved")], check=True)
subprocess.run([*rbs, "--out", str(out / "ours")], check=True)
same = pq.read_table(out / "moved" / "signals.parquet").equals(
    pq.read_table(out / "ours" / "signals.parquet")
)
print("the same signals on both DBCs:", same)
assert same
