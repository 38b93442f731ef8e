"""The site's pictures, drawn when it is built (`conf.py` calls `draw`), into
docs/_generated (never committed):

- the architecture's diagrams (`diagrams`);
- the getting-started page's plot, from the very run that page shows;
- the diagnosis across severities, from the figures `benchmarks/severities.py` measured
  (docs/figures/severity.json, committed);
- the reproduction page's figures: Figs. 13-15, the A-curve and confusion matrices, from
  ``runs/paper`` where ``rbs reproduce`` has made it (as `.ci/run` does before the tests),
  else from a small data set made here (a minute of Profile 1, nominal and F2, F9, F12), which
  the page then says.

What is there already is kept: delete docs/_generated to draw afresh.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import diagrams

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "_generated"
RBS = [sys.executable, "-m", "cosim.cli"]
#: (the page's name, where `rbs reproduce` puts it, under the data set folder)
PAPER = [
    ("fig13.png", "figures/fig13_message_rate_histogram.png"),
    ("fig14.png", "figures/fig14_residual_F2.png"),
    ("fig15.png", "figures/fig15_message_rate_F12.png"),
    ("a_curve.png", "diagnosis/a_curve.png"),
    ("confusion-dmfd.png", "diagnosis/confusion-dmfd.png"),
    ("confusion-mpls-svm.png", "diagnosis/confusion-mpls-svm.png"),
]
SMALL = ["--profiles", "profile1", "--faults", "F2", "F9", "F12", "--duration", "60"]
SMALL += ["--onset", "20", "--noise-copies", "6"]


def _rbs(*args: str, cwd: Path = ROOT) -> None:
    done = subprocess.run([*RBS, *args], capture_output=True, text=True, cwd=cwd)
    if done.returncode:
        raise RuntimeError(f"rbs {' '.join(args)}: {done.stderr.strip()[-500:]}")


def first_fault(target: Path) -> None:
    run = ["run", "profile1", "--duration", "60", "--fault", "F7:onset=20", "--trace"]
    _rbs(*run, "--out", "runs/f7", cwd=OUT)  # as the page says, so named in the plot
    _rbs("plot", "runs/f7", "--out", str(target), cwd=OUT)


def paper(folder: Path) -> None:
    """The reproduction page's figures, and ``source.md``: which data set they are of."""
    folder.mkdir(parents=True, exist_ok=True)
    source = ROOT / "runs" / "paper"
    if all((source / p).is_file() for _, p in PAPER):
        said = "These figures are of `runs/paper`, as `rbs reproduce` made it for this build."
    else:
        source = OUT / "runs" / "small"
        _rbs("matrix", *SMALL, "--out", str(source))
        _rbs("diagnose", str(source))
        said = (
            "`runs/paper` was not there when this site was built, so these figures are of a "
            "small data set made for it (a minute of Profile 1: nominal, F2, F9 and F12, six "
            "noise copies each): run `rbs reproduce` first for the paper's."
        )
    for name, path in PAPER:
        shutil.copyfile(source / path, folder / name)
    (folder / "source.md").write_text(said + "\n")


def draw() -> None:
    OUT.mkdir(exist_ok=True)
    if not all((OUT / n).is_file() for n in ("layers.png", "tick.png", "matrix.png")):
        diagrams.draw(OUT)
    if not (OUT / "first_fault.png").is_file():
        first_fault(OUT / "first_fault.png")
    if not (OUT / "paper" / "source.md").is_file():
        paper(OUT / "paper")
    severity(HERE / "figures" / "severity.json", OUT / "severity.png")


def severity(record: Path, target: Path) -> None:
    """Accuracy against severity, each method, as the benchmark measured it."""
    import json

    from studies.figures import severity_png

    figures = json.loads(record.read_text())
    title = f"fitted on {figures['trained_on']} (0.1); tested on Profiles 3 + 4"
    severity_png(figures["accuracy"], title, target)
