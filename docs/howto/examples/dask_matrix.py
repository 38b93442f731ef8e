"""How-to: scale a matrix out with Dask (docs/howto/dask.md), worked: a Dask cluster of two
worker processes on this machine stands in for one of many machines; ``rbs matrix
--scheduler`` runs the cases on it and writes the same data set as the local pool.
``python docs/howto/examples/dask_matrix.py [OUT]``"""

import json
import subprocess
import sys
from pathlib import Path

from distributed import LocalCluster

out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/dask")
rbs = [sys.executable, "-m", "cosim.cli", "matrix", "--profiles", "profile1"]
rbs += ["--faults", "F7", "F12", "--duration", "30", "--onset", "10", "--noise-copies", "2"]
if __name__ == "__main__":
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster:
        print("the Dask scheduler:", cluster.scheduler_address)
        subprocess.run(
            [*rbs, "--scheduler", cluster.scheduler_address, "--out", str(out / "dask")], check=True
        )
    subprocess.run([*rbs, "--workers", "2", "--out", str(out / "pool")], check=True)
    a, b = (json.loads((out / d / "dataset.json").read_text()) for d in ("dask", "pool"))
    print("complete on both:", a["complete"], b["complete"])
    assert a["complete"] and b["complete"]
