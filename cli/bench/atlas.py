"""The stability atlas: each method's error against the condition under which it fails, as curves.

A suite contributes curves through its ``atlas(quick) -> list[dict]``; each curve is made with
:func:`curve` from measured points, computed in process with the library's public array functions against
analytic truth (no CLI is spawned). A curve holds:

``family``       the study, e.g. "height methods vs frequency" (one panel of atlas.png per family)
``suite``        the suite, ``method`` the method (matched with the suite's rows for bench.md's lines)
``condition``    the x axis, e.g. "cycles per texel"; ``x`` and ``error`` the measured points
``error_unit``   the y axis; ``tolerance`` the default tolerance the crossing is taken against
``tolerance_source``  where the tolerance comes from (the library's default, or the bench's choice)
``fails``        where the error crosses the tolerance, in words ("beyond 0.19 cycles per texel"),
                 interpolated between the bracketing points (linearly in log x and log error)
"""
from __future__ import annotations

import math

import numpy as np


def _interpolate_crossing(x0, e0, x1, e1, tol, log_x):
    """The x between (x0, e0) and (x1, e1) where the error equals ``tol`` (log error, log or linear x)."""
    f = lambda e: math.log(max(e, 1e-300))  # noqa: E731
    t = (f(tol) - f(e0)) / (f(e1) - f(e0)) if f(e1) != f(e0) else 0.5
    if log_x and x0 > 0 and x1 > 0:
        return math.exp(math.log(x0) + t * (math.log(x1) - math.log(x0)))
    return x0 + t * (x1 - x0)


def crossings(x, error, tolerance, log_x=True) -> list[tuple[float, str]]:
    """Each x where ``error`` crosses ``tolerance``: ``(x, "up")`` where it starts failing, ``"down"`` where
    it starts holding, in increasing x."""
    out = []
    for i in range(len(x) - 1):
        a, b = error[i] > tolerance, error[i + 1] > tolerance
        if a != b:
            xc = _interpolate_crossing(x[i], error[i], x[i + 1], error[i + 1], tolerance, log_x)
            out.append((xc, "up" if b else "down"))
    return out


def _g(v) -> str:
    return f"{v:.2g}" if abs(v) < 100 else f"{v:.0f}"


def fails_text(x, error, tolerance, condition: str, log_x=True) -> str:
    """Where the method fails, in words: "beyond 0.19 cycles per texel", "below 0.02 ...", or the range."""
    x, error = list(map(float, x)), list(map(float, error))
    cross = crossings(x, error, tolerance, log_x)
    if not cross:
        if error[0] > tolerance:
            return f"everywhere tested ({_g(x[0])} to {_g(x[-1])} {condition}; least error {_g(min(error))})"
        return f"nowhere up to {_g(x[-1])} {condition} (largest error {_g(max(error))})"
    parts = []
    if error[0] > tolerance:
        parts.append(f"below {_g(cross[0][0])}")
    for i, (xc, way) in enumerate(cross):
        if way == "up":
            nxt = cross[i + 1][0] if i + 1 < len(cross) else None
            parts.append(f"beyond {_g(xc)}" if nxt is None else f"between {_g(xc)} and {_g(nxt)}")
    return " and ".join(parts) + f" {condition}"


def curve(family: str, suite: str, method: str, condition: str, x, error, error_unit: str, tolerance: float,
          log_x: bool = True, **extra) -> dict:
    """One atlas curve (see the module docstring), with its crossing of ``tolerance`` found."""
    x = [float(v) for v in x]
    error = [float(v) for v in error]
    cross = crossings(x, error, tolerance, log_x)
    return {"family": family, "suite": suite, "method": method, "condition": condition, "x": x, "error": error,
            "error_unit": error_unit, "tolerance": float(tolerance), "log_x": log_x,
            "crossing": cross[0][0] if cross else None,
            "fails": fails_text(x, error, tolerance, condition, log_x), **extra}


def atlas_markdown(curves: list[dict]) -> list[str]:
    """bench.md's atlas section: per family, one line per method saying where it crosses the tolerance."""
    lines = ["## Stability atlas", "",
             "Each method's error against the condition under which it fails (atlas.png); a method fails "
             "where its error exceeds the default tolerance.", ""]
    for family in dict.fromkeys(c["family"] for c in curves):
        sel = [c for c in curves if c["family"] == family]
        source = sel[0].get("tolerance_source")
        lines += [f"### {family}", "", f"{sel[0]['error_unit']} against {sel[0]['condition']}; "
                  f"tolerance {_g(sel[0]['tolerance'])}" + (f" ({source})" if source else ""), ""]
        notes = list(dict.fromkeys(c["note"] for c in sel if c.get("note")))
        lines += [f"_{n}_" for n in notes] + ([""] if notes else [])
        lines += [f"- {c.get('label', c['method'])}: fails {c['fails']}" for c in sel]
        lines.append("")
    lines += ["![stability atlas](atlas.png)", ""]
    return lines


def atlas_chart(curves: list[dict], path, machine: dict) -> int:
    """atlas.png: one panel per family, each method's error against its condition, the tolerance drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .report import ERROR_FLOOR, _save

    families = list(dict.fromkeys(c["family"] for c in curves))
    cols = min(3, len(families))
    rows = math.ceil(len(families) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 4.0 * rows), dpi=90, squeeze=False)
    colours = plt.get_cmap("tab10")
    for ax, family in zip(axes.flat, families):
        sel = [c for c in curves if c["family"] == family]
        for i, c in enumerate(sel):
            y = np.maximum(ERROR_FLOOR, np.asarray(c["error"]))
            ax.plot(c["x"], y, marker="o", ms=3, lw=1.2, color=colours(i % 10), label=c.get("label", c["method"]))
            if c["crossing"] is not None:
                ax.plot([c["crossing"]], [c["tolerance"]], marker="x", ms=8, mew=2, color=colours(i % 10))
        tol = sel[0]["tolerance"]
        ax.axhline(tol, color="black", ls="--", lw=0.9, label=f"tolerance {_g(tol)}")
        ax.set_yscale("log")
        if sel[0]["log_x"]:
            ax.set_xscale("log")
        ax.set_title(family, fontsize=9)
        ax.set_xlabel(sel[0]["condition"], fontsize=8)
        ax.set_ylabel(sel[0]["error_unit"], fontsize=7)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=6, loc="best")
    for ax in list(axes.flat)[len(families):]:
        ax.set_visible(False)
    fig.suptitle("bakekit stability atlas: error against the condition where each method fails (x: crossing)",
                 fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return len(curves)
