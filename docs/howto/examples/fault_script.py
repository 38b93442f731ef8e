"""How-to: a fault script of your own (docs/howto/fault-script.md), worked: runs a minute of
Profile 1 with `stuck_soc.py` from 20 s and shows what it did.
``python docs/howto/examples/fault_script.py [OUT]``"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

HERE = Path(__file__).resolve().parent
out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/stuck-soc")
rbs = [sys.executable, "-m", "cosim.cli"]  # the `rbs` command of this environment
fault = f"{HERE / 'stuck_soc.py'}:onset=20"
run = ["run", "profile1", "--duration", "60", "--fault", fault, "--out", str(out)]
subprocess.run([*rbs, *run], check=True)

ledger = json.loads((out / "faults.json").read_text())
print("the ledger:", ledger[0]["fault"], ledger[0]["description"], "from", ledger[0]["onset"], "s")
table = pq.read_table(out / "signals.parquet")
t, soc = table.column("time").to_numpy(), table.column("Battery_SOC").to_numpy()
before, after = soc[(t >= 5) & (t < 20)], soc[t >= 20.5]
print(
    f"SOC on the bus: {before.min():.4f}..{before.max():.4f} before 20 s, {np.unique(after)} after"
)
assert len(np.unique(after)) == 1 and before.max() > before.min()
