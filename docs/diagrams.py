"""The site's diagrams, drawn with matplotlib when it is built (`pictures`): the layers of
the house and what each may import (`tests/test_layers.py`'s rules), and the flow of one
tick. ``python docs/diagrams.py DIR`` draws them into DIR."""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

#: (name, what it holds, x, y) of each layer, the kernel at the bottom
LAYERS = [
    (
        "cosim",
        "kernel: codec, node runtime, buses,\nlockstep, logger, run folder, transports",
        3.0,
        0.0,
    ),
    ("plant", "the FMU (C), its build,\nthe plant node", 0.0, 1.6),
    ("ecus", "driver and the six ECUs", 2.0, 1.6),
    ("faults", "the fault-script API, F2-F17", 4.0, 1.6),
    ("diagnosis.online", "bus monitor,\nresidual test", 6.0, 1.6),
    ("diagnosis", "offline methods:\nscikit-learn estimators", 8.0, 1.6),
    ("scenarios", "scenarios, run plan, runs,\nrbs run / node / dump / monitor", 3.0, 3.2),
    ("studies", "matrix, data set, Table 4,\nrbs matrix / diagnose / reproduce", 6.0, 4.8),
]
IMPORTS = [
    ("plant", "cosim"), ("ecus", "cosim"), ("faults", "cosim"), ("diagnosis.online", "cosim"),
    ("diagnosis", "cosim"), ("scenarios", "plant"), ("scenarios", "ecus"),
    ("scenarios", "faults"), ("scenarios", "diagnosis.online"), ("studies", "scenarios"),
    ("studies", "diagnosis"),
]  # fmt: skip
TICK = [
    ("receive phase", "every frame of tick k-1,\nin canonical order, to each\nnode receiving it"),
    ("transmit phase", "each node steps at t = k dt\n(hooks: on_tick, on_tx)\nand sends its due"),
    ("the bus", "in process (ideal or timed),\nUDP multicast, vcan0, SIL Kit:\nthe same frames"),
    ("the logger", "S1..S25 every 0.1 s,\nthe trace (BLF, ASC, candump)"),
]
MATRIX = [
    ("the cases", "each profile x (nominal\n+ each fault): a run plan\nof its own"),
    ("the workers", "a process pool or Dask:\neach case a run, with\nthe bus monitor beside it"),
    ("the data set", "X, rates, counters, labels\n(zarr, a chunk a pattern);\nthe manifest last"),
    ("rbs diagnose", "pattern rows into the\nestimators, 5x2 cross-\nvalidation: Table 4"),
]


def _box(ax, x, y, w, h, title, text, colour):
    ax.add_patch(FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="round,pad=0.05",
                                fc=colour, ec="#33415c", lw=1.2))  # fmt: skip
    ax.text(x, y + h / 2 - 0.12, title, ha="center", va="top", fontsize=10, weight="bold")
    ax.text(x, y - 0.17, text, ha="center", va="center", fontsize=7)


def layers(path: Path) -> None:
    fig, ax = plt.subplots(figsize=(10, 5.2))
    where = {name: (x, y) for name, _, x, y in LAYERS}
    for a, b in IMPORTS:
        (xa, ya), (xb, yb) = where[a], where[b]
        ax.add_patch(FancyArrowPatch((xa, ya - 0.55), (xb, yb + 0.55), arrowstyle="-|>",
                                     mutation_scale=12, color="#7d8597", lw=1))  # fmt: skip
    for name, text, x, y in LAYERS:
        colour = "#dbe9f6" if name == "cosim" else "#eef3e2"
        _box(ax, x, y, 1.9 if name != "cosim" else 3.6, 1.2, name, text, colour)
    ax.text(4.0, 5.75, "Imports go one way (an arrow: may import); tests/test_layers.py checks "
            "every module", ha="center", fontsize=9)  # fmt: skip
    ax.set_xlim(-1.2, 9.2)
    ax.set_ylim(-0.8, 6.0)
    ax.axis("off")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def flow(path: Path, boxes, caption: str) -> None:
    """Boxes left to right, an arrow between each two."""
    fig, ax = plt.subplots(figsize=(10, 2.3))
    for i, (title, text) in enumerate(boxes):
        _box(ax, i * 2.6, 0, 2.3, 1.4, title, text, "#eef3e2" if i < 2 else "#dbe9f6")
        if i < len(boxes) - 1:
            ax.add_patch(FancyArrowPatch((i * 2.6 + 1.15, 0), (i * 2.6 + 1.45, 0),
                                         arrowstyle="-|>", mutation_scale=12))  # fmt: skip
    ax.text(3.9, 0.95, caption, ha="center")
    ax.set_xlim(-1.3, 9.2)
    ax.set_ylim(-0.8, 1.2)
    ax.axis("off")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def draw(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    layers(folder / "layers.png")
    flow(folder / "tick.png", TICK, "one tick k of the lockstep (10 ms of virtual time)")
    flow(folder / "matrix.png", MATRIX, "one matrix, then its diagnosis")


if __name__ == "__main__":
    draw(Path(sys.argv[1]))
