"""How-to: plug your own scikit-learn estimator into ``rbs diagnose``
(docs/howto/estimator.md), worked: a small data set (a minute of Profile 1, nominal and two
faults, six noise copies each), then 5x2 cross-validation of `own_estimator.centroids`
beside DMFD. ``python docs/howto/examples/diagnose_own.py [OUT]``"""

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/small")
rbs = [sys.executable, "-m", "cosim.cli"]
matrix = [
    "matrix",
    "--profiles",
    "profile1",
    "--faults",
    "F7",
    "F12",
    "--duration",
    "60",
    "--onset",
    "20",
]
subprocess.run([*rbs, *matrix, "--noise-copies", "6", "--out", str(out)], check=True)
mine = f"{HERE / 'own_estimator.py'}:centroids"
done = subprocess.run(
    [*rbs, "diagnose", str(out), "--methods", "DMFD", mine, "--workers", "1"],
    check=True,
    capture_output=True,
    text=True,
)
print(done.stdout)
assert mine in done.stdout
