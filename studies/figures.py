"""The paper's detection figures from a data set, as PNG: Fig. 13 (message-rate histogram
with Th_low and Th_high), Fig. 14 (windowed squared residuals under F2 with the threshold)
and Fig. 15 (the message rate under F12)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.files import save_figure
from diagnosis.residuals import CUSUM_FLOORS, Thresholds, cusum, statistic
from studies.dataset import Dataset


def _rates(run: Path, message: str) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    import pyarrow.parquet as pq

    table = pq.read_table(run / "rates.parquet")
    meta = table.schema.field(message).metadata or {}
    th = (float(meta.get(b"th_low", b"nan")), float(meta.get(b"th_high", b"nan")))
    return table.column("time").to_numpy(), table.column(message).to_numpy(), th


def _pattern(ds: Dataset, label: int, copy: int = 0) -> int | None:
    found = np.nonzero((ds.label == label) & (ds.copy == min(copy, ds.copy.max())))[0]
    return int(found[0]) if len(found) else None


def _onset(ds: Dataset, pattern: int) -> float:
    return min(f["onset"] for f in ds.ledger(pattern))


def _over_time(ax, limit: float, limit_label: str, onset: float, fault: str, ylabel, title):
    """A quantity over a run's time, with its test's limit and the fault's onset."""
    ax.axhline(limit, color="r", ls="--", label=limit_label)
    ax.axvline(onset, color="k", lw=1, label=f"{fault} onset")
    ax.set(xlabel="time (s)", ylabel=ylabel, title=title)


def figures(ds: Dataset, thresholds: dict[str, Thresholds], out: Path) -> list[Path]:
    """Draws whichever of the three figures the data set has the patterns for."""
    out.mkdir(parents=True, exist_ok=True)
    nominal, f9, f2, f12 = (_pattern(ds, n) for n in (0, 9, 2, 12))
    made = []
    if nominal is not None:
        made.append(_fig13(ds, nominal, f9, out / "fig13_message_rate_histogram.png"))
    if f2 is not None:
        made.append(_fig14(ds, f2, thresholds, out / "fig14_residual_F2.png"))
    if f12 is not None:
        made.append(_fig15(ds, f12, out / "fig15_message_rate_F12.png"))
    return made


def _fig13(ds: Dataset, nominal: int, f9: int | None, path: Path) -> Path:
    """The message-rate histogram of EngineParam_ECU, nominal and under F9."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    _, counts, (low, high) = _rates(ds.run(nominal), "EngineParam_ECU")
    bins = np.arange(counts.min() - 30.5, counts.max() + 2.5)
    ax.hist(counts[1:], bins=bins, label="nominal", color="tab:blue")
    if f9 is not None:
        _, faulty, _ = _rates(ds.run(f9), "EngineParam_ECU")
        onset = int(_onset(ds, f9))
        ax.hist(faulty[onset + 1 :], bins=bins, label="F9 (12 % loss)", color="tab:red")
    if low == high:
        ax.axvline(low, color="k", ls="--", lw=1, label=f"Th_low = Th_high = {low:g}")
    else:
        ax.axvline(low, color="k", ls="--", lw=1, label=f"Th_low = {low:g}")
        ax.axvline(high, color="k", ls=":", lw=1, label=f"Th_high = {high:g}")
    ax.set(
        xlabel="EngineParam_ECU frames per 1 s window",
        ylabel="windows",
        title="Message-rate test (cf. Fig. 13)",
    )
    ax.legend()
    return save_figure(fig, path)


def _fig14(ds: Dataset, f2: int, thresholds: dict[str, Thresholds], path: Path) -> Path:
    """The windowed residual of the battery current under F2 with its threshold (eq. 26),
    and the CUSUM beside it with its own."""
    import matplotlib.pyplot as plt

    name = "Battery_Current"
    j = ds.signals.index(name)
    profile = ds.profiles[ds.profile[f2]]
    ref, r = ds.reference[ds.profile[f2]], ds.X[f2].T
    th = thresholds[profile]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    g = cusum(r, ref)[:, :, j]
    panels = [(statistic(r, ref)[:, j], th.sums[j], "S", "windowed sum of squares")]
    panels += [
        (g[f], th.cusum[f, j], "G", f"CUSUM, floor {floor:g}")
        for f, floor in enumerate(CUSUM_FLOORS)
    ]
    t = np.arange(len(ref)) * ds.period
    for ax, (v, limit, symbol, ylabel) in zip(axes, panels, strict=True):
        ax.semilogy(t[: len(v)], np.maximum(v, 1e-3), lw=0.7, label=f"{symbol} of {name} (S7)")
        _over_time(ax, limit, "threshold", _onset(ds, f2), "F2", ylabel, "")
        ax.legend(loc="lower right")
    for ax in axes[:-1]:
        ax.set(xlabel="")
    axes[0].set(title=f"Residual tests under F2, {profile} (cf. Fig. 14)")
    return save_figure(fig, path)


def _fig15(ds: Dataset, f12: int, path: Path) -> Path:
    """BattParam_ECU's message rate under F12, the babbling idiot."""
    import matplotlib.pyplot as plt

    t, counts, (_, high) = _rates(ds.run(f12), "BattParam_ECU")
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.step(t, counts, where="post", label="BattParam_ECU")
    ax.set_yscale("log")
    _over_time(
        ax,
        high,
        "Th_high",
        _onset(ds, f12),
        "F12",
        "frames per 1 s window",
        "Message rate under F12, babbling idiot (cf. Fig. 15)",
    )
    ax.legend()
    return save_figure(fig, path)


def confusion_png(confusion: np.ndarray, labels: list[str], title: str, path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    ax.imshow(confusion, cmap="Blues")
    ax.set_xticks(range(len(labels)), labels, rotation=90)
    ax.set_yticks(range(len(labels)), labels)
    for (i, j), v in np.ndenumerate(confusion):
        if v:
            ax.text(
                j,
                i,
                str(v),
                ha="center",
                va="center",
                fontsize=7,
                color="white" if v > confusion.max() / 2 else "black",
            )
    ax.set(xlabel="predicted", ylabel="true", title=title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def severity_png(accuracy: dict[str, dict[str, float]], title: str, path) -> Path:
    """Each method's accuracy (%) against the faults' severity: ``{method: {Delta: %}}``."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.8))
    colours, markers = plt.get_cmap("tab20").colors, "osD^vP*Xh<>p"
    for i, (method, points) in enumerate(accuracy.items()):
        deltas = sorted(points, key=float)
        # one colour and marker a method (methods with the same figures stay told apart)
        style = dict(color=colours[(2 * i + (2 * i) // 20) % 20], marker=markers[i % 12])
        ax.plot(
            [float(d) for d in deltas],
            [points[d] for d in deltas],
            "-",
            label=method,
            lw=2.5 if method == "DMFD" else 1.2,
            **style,
        )
    ax.set_xscale("log", base=2)
    ticks = sorted({float(d) for points in accuracy.values() for d in points})
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.set(xlabel="severity Delta of every sensor and parametric fault", ylabel="accuracy (%)")
    ax.set(title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
