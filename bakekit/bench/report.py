"""The benchmark report: one table (CSV, JSON, Markdown) and one speed-versus-accuracy chart (PNG).

The chart has one panel per suite; each plots, for every row with both a time and an error, the time per
megapixel (compute seconds divided by ``mpix``) against the error, log axes, one point per method and
size, one colour and marker per error unit. Errors of exactly zero sit on the chart's floor and are labelled so.
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from ..io.paths import atomic_path, write_bytes_atomic

ERROR_FLOOR = 1e-7
COLUMNS = ("suite", "method", "size", "compute_s", "encode_s", "mpix", "error", "error_unit", "note")


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def table_markdown(rows: list[dict], machine: dict) -> str:
    extra = sorted({k for r in rows for k in r} - set(COLUMNS))
    cols = list(COLUMNS) + extra
    lines = ["# bakekit benchmark", "", "Machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()), "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def table_csv(rows: list[dict]) -> str:
    extra = sorted({k for r in rows for k in r} - set(COLUMNS))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(COLUMNS) + extra, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _fmt(v) for k, v in r.items()})
    return buf.getvalue()


def chart(rows: list[dict], path: str | os.PathLike, machine: dict) -> int:
    """Write the speed-versus-accuracy chart, one panel per suite; return the number of points plotted."""
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = [r for r in rows if r.get("compute_s") and r.get("error") is not None and r.get("mpix")
              and not r.get("whole_process")]
    suites = sorted({r["suite"] for r in points}) or ["(none)"]
    cols = min(3, len(suites))
    nrows = math.ceil(len(suites) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(6.2 * cols, 4.6 * nrows), dpi=90, squeeze=False)
    markers = "o^sDvP*X"
    colours = plt.get_cmap("tab10")
    for ax, suite in zip(axes.flat, suites):
        sel_suite = [r for r in points if r["suite"] == suite]
        units = sorted({r.get("error_unit", "") for r in sel_suite})
        for ui, unit in enumerate(units):
            sel = [r for r in sel_suite if r.get("error_unit", "") == unit]
            x = [r["compute_s"] / r["mpix"] for r in sel]
            y = [max(ERROR_FLOOR, float(r["error"])) for r in sel]
            ax.scatter(x, y, color=colours(ui % 10), marker=markers[ui % len(markers)], s=36, label=unit)
            for r, xi, yi in zip(sel, x, y):
                label = f"{r['method']} {r.get('field', '')} {r.get('size', '')}".replace("  ", " ")
                if float(r["error"]) <= ERROR_FLOOR:
                    label += " (error 0)"
                ax.annotate(label, (xi, yi), fontsize=5.5, xytext=(3, 3), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(suite, fontsize=10)
        ax.set_xlabel("compute time per megapixel (s)", fontsize=8)
        ax.set_ylabel("error against analytic truth", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        if sel_suite:
            ax.legend(fontsize=6, loc="best")
    for ax in list(axes.flat)[len(suites):]:
        ax.set_visible(False)
    fig.suptitle("bakekit: speed against accuracy (" + ", ".join(
        f"{k} {v}" for k, v in machine.items() if k in ("cpu", "cpus", "memory_gb", "load_average")) + ")",
        fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})
    plt.close(fig)
    return len(points)


def write_report(rows: list[dict], folder: str | os.PathLike, machine: dict) -> list[dict]:
    """Write ``bench.csv``, ``bench.json``, ``bench.md`` and ``bench.png`` into ``folder``; return output infos."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    outputs = []
    for name, text in (("bench.csv", table_csv(rows)),
                       ("bench.json", json.dumps({"machine": machine, "rows": rows}, indent=2, default=str)),
                       ("bench.md", table_markdown(rows, machine))):
        write_bytes_atomic(folder / name, text.encode())
        outputs.append({"path": str(folder / name), "bytes": len(text.encode())})
    n = chart(rows, folder / "bench.png", machine)
    outputs.append({"path": str(folder / "bench.png"), "points": n, "bytes": (folder / "bench.png").stat().st_size})
    return outputs
