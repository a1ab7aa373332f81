"""The benchmark report: ``bench.md`` people read, ``bench.csv``/``bench.json`` for scripts, and charts.

* ``bench.md``: the machine and its load; per suite, one line per method (speed, error, where it fails,
  the last from the stability atlas) and one small table holding only that suite's columns; then the
  atlas's crossings; then, with ``--compare``, what got faster or slower.
* ``bench-<suite>.png``: time per megapixel against error, log axes, one colour and marker per method
  (named in the legend, so no label overlaps a point), the sizes of a method joined by a line, and the
  Pareto front (no other point is both faster and more accurate) drawn as a dashed staircase.
* ``atlas.png``: see :mod:`.atlas`.

Errors of exactly zero sit on the chart's floor (``ERROR_FLOOR``) and the table says 0.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from bakekit.errors import OptionError
from bakekit.io.paths import atomic_path, write_bytes_atomic

ERROR_FLOOR = 1e-7
# a shared 2-core machine: the same run differs by up to this factor either way, so only changes
# beyond it are flagged by --compare
NOISE_BAND = 1.3
SHORTEST_JUDGED_S = 0.01  # below this a single timing is mostly scheduler noise: listed, never flagged
SHARED = ("suite", "method", "size", "compute_s", "encode_s", "mpix", "error", "error_unit")
NEVER_IN_TABLES = {"suite", "note", "timings", "error_unit", "whole_process", "skipped", "load_average",
                   "maxrss_mb", "summary"}


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if value == 0:
            return "0"
        if math.isnan(value):
            return "nan"
        return f"{value:.3g}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in value.items())
    return str(value)


def time_of(row: dict) -> float | None:
    """The seconds a row is judged by: the whole process when it ran as one, else the compute."""
    t = row.get("whole_process_s") or row.get("compute_s")
    return float(t) if t else None


def seconds_per_mpix(row: dict) -> float | None:
    t, mpix = row.get("compute_s"), row.get("mpix")
    if not t or not mpix or row.get("whole_process"):
        return None
    return float(t) / float(mpix)


def suite_columns(suite: str, rows: list[dict]) -> list[str]:
    """The columns of one suite's table: the shared ones it fills, then its declared (or own) extra keys."""
    from . import SUITES, suite_module

    declared = None
    if suite in SUITES:
        declared = getattr(suite_module(suite), "COLUMNS", None)
    filled = {k for r in rows for k, v in r.items() if v not in (None, "")}
    units = {r.get("error_unit") for r in rows}
    cols = [c for c in ("method", "size", "compute_s", "encode_s") if c in filled]
    if any(seconds_per_mpix(r) for r in rows):
        cols.append("s_per_mpix")
    if "error" in filled:
        cols.append("error")
    if len(units) > 1:
        cols.append("error_unit")
    extra = declared if declared is not None else sorted(filled - set(SHARED) - NEVER_IN_TABLES)
    return cols + [c for c in extra if c in filled and c not in cols]


def _cell(row: dict, col: str) -> str:
    if col == "s_per_mpix":
        return _fmt(seconds_per_mpix(row))
    return _fmt(row.get(col))


def _range(values) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return ""
    lo, hi = min(values), max(values)
    return _fmt(lo) if math.isclose(lo, hi, rel_tol=0.05) else f"{_fmt(lo)}-{_fmt(hi)}"


def method_lines(suite: str, rows: list[dict], curves: list[dict]) -> list[str]:
    """One line per method of a suite: its speed, its error, and where it fails (from the atlas)."""
    lines = []
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for method in methods:
        sel = [r for r in rows if r["method"] == method]
        parts = []
        speed = [seconds_per_mpix(r) for r in sel]
        if any(speed):
            parts.append(f"{_range(speed)} s per Mpix")
        else:
            times = [time_of(r) for r in sel]
            if any(times):
                parts.append(f"{_range(times)} s")
        errors = [float(r["error"]) for r in sel if r.get("error") is not None]
        if errors:
            unit = sel[0].get("error_unit") or ""
            parts.append(f"error {_range(errors)} ({unit})" if unit else f"error {_range(errors)}")
        fails = [f"{c['family']}" + (f" ({c['label']})" if c.get("label") else "") + f": {c['fails']}" for c in curves
                 if c.get("suite") == suite and c.get("method") == method and c.get("fails")]
        if sel[0].get("summary"):  # a suite's own words for the line (peers: both times and the ratio)
            parts = [sel[0]["summary"]]
        if fails:
            parts.append("fails " + "; ".join(fails))
        if sel[0].get("skipped"):
            parts = [sel[0]["skipped"]]
        lines.append(f"- **{method}**: " + ", ".join(parts) if parts else f"- **{method}**")
    return lines


def table_groups(rows: list[dict]) -> list[list[dict]]:
    """A suite's rows split into tables of rows that share their columns: rows whose own keys are a subset
    of another group's join it, so a study's rows stay together and a second study gets its own table."""
    def own(r):
        return frozenset(k for k, v in r.items() if v not in (None, "") and k not in SHARED and k not in NEVER_IN_TABLES)

    groups: list[tuple[set, list[dict]]] = []
    for r in rows:
        keys = own(r)
        for g_keys, g_rows in groups:
            if keys <= g_keys or g_keys <= keys:
                g_keys |= keys
                g_rows.append(r)
                break
        else:
            groups.append((set(keys), [r]))
    return [g for _, g in groups]


def _table(rows: list[dict], cols: list[str]) -> list[str]:
    heads = {"compute_s": "compute s", "encode_s": "encode s", "s_per_mpix": "s per Mpix"}
    out = ["| " + " | ".join(heads.get(c, c.replace("_", " ")) for c in cols) + " |",
           "|" + "|".join("---" for _ in cols) + "|"]
    out += ["| " + " | ".join(_cell(r, c) for c in cols) + " |" for r in rows]
    return out


def markdown(rows: list[dict], curves: list[dict], machine: dict, changes: dict | None = None,
             quick: bool = False) -> str:
    suites = list(dict.fromkeys(r["suite"] for r in rows))
    lines = ["# bakekit benchmark" + (" (--quick: small sizes, not a measurement)" if quick else ""), "",
             "Machine: " + ", ".join(f"{k} {_fmt(v) if not isinstance(v, list) else v}" for k, v in machine.items()),
             "", "Times are the best of a few runs on a machine others share: differences under "
             f"{NOISE_BAND:.1f}x are noise. Errors are against analytic truth.", ""]
    for suite in suites:
        sel = [r for r in rows if r["suite"] == suite]
        lines += [f"## {suite}", ""]
        lines += method_lines(suite, sel, curves) + [""]
        measured = [r for r in sel if not r.get("skipped")]
        for group in table_groups(measured):
            units = list(dict.fromkeys(r.get("error_unit") for r in group if r.get("error_unit")))
            if len(units) == 1:
                lines += [f"error: {units[0]}", ""]
            lines += _table(group, suite_columns(suite, group)) + [""]
        notes = list(dict.fromkeys(r["note"] for r in measured if r.get("note")))
        lines += [f"- {n}" for n in notes] + ([""] if notes else [])
        if chart_points(sel) and _charted(suite):
            lines += [f"![{suite}: time against error](bench-{suite}.png)", ""]
    if curves:
        from .atlas import atlas_markdown

        lines += atlas_markdown(curves)
    if changes is not None:
        lines += ["## Changes since the previous run", "", "```", compare_text(changes, changes.get("previous", "")),
                  "```", ""]
    return "\n".join(lines).rstrip() + "\n"


def table_csv(rows: list[dict]) -> str:
    extra = sorted({k for r in rows for k in r} - set(SHARED))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(SHARED) + extra, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _fmt(v) for k, v in r.items()})
    return buf.getvalue()


# --------------------------------------------------------------------------------------------------
# charts
# --------------------------------------------------------------------------------------------------
def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points no other point beats on both time and error (both smaller is better), by time."""
    front, best = [], math.inf
    for x, y in sorted(points):
        if y < best:
            front.append((x, y))
            best = y
    return front


def chart_points(rows: list[dict]) -> list[dict]:
    """The rows a suite chart plots: a time per megapixel and an error, in the suite's main error unit."""
    pts = [r for r in rows if seconds_per_mpix(r) and r.get("error") is not None
           and math.isfinite(float(r["error"]))]
    if not pts:
        return []
    units = [r.get("error_unit") for r in pts]
    main = max(set(units), key=units.count)
    return [r for r in pts if r.get("error_unit") == main]


def _charted(suite: str) -> bool:
    from . import SUITES, suite_module

    return suite not in SUITES or getattr(suite_module(suite), "CHART", True)


def suite_chart(suite: str, rows: list[dict], path, machine: dict) -> int:
    """Write one suite's time-against-error chart; return the number of points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = chart_points(rows)
    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=100)
    colours = plt.get_cmap("tab10")
    markers = "o^sDvP*Xh<>"
    methods = list(dict.fromkeys(r["method"] for r in pts))
    for i, method in enumerate(methods):
        sel = sorted((r for r in pts if r["method"] == method), key=lambda r: r.get("size") or 0)
        x = [seconds_per_mpix(r) for r in sel]
        y = [max(ERROR_FLOOR, float(r["error"])) for r in sel]
        label = method + (" (error 0)" if any(float(r["error"]) <= ERROR_FLOOR for r in sel) else "")
        sizes = sorted({r.get("size") for r in sel if r.get("size")})
        if len(sizes) > 1:
            label += f"  [{sizes[0]}..{sizes[-1]}]"
        ax.plot(x, y, color=colours(i % 10), marker=markers[i % len(markers)], ms=6, lw=0.8, label=label)
    front = pareto_front([(seconds_per_mpix(r), max(ERROR_FLOOR, float(r["error"]))) for r in pts])
    if front:
        fx, fy = [p[0] for p in front], [p[1] for p in front]
        ax.step(fx, fy, where="post", color="black", ls="--", lw=1.0, label="Pareto front", zorder=0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("compute time per megapixel (s), lower is faster")
    ax.set_ylabel((pts[0].get("error_unit") if pts else "error") + ", lower is better", fontsize=8)
    ax.set_title(f"{suite}: speed against accuracy", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    if pts:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    fig.text(0.01, 0.01, ", ".join(f"{k} {v}" for k, v in machine.items() if k in ("cpu", "cpus", "load_average")),
             fontsize=6, color="0.4")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return len(pts)


def _save(fig, path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})


# --------------------------------------------------------------------------------------------------
# --compare
# --------------------------------------------------------------------------------------------------
def row_key(row: dict) -> str:
    return " | ".join(str(row.get(k, "")) for k in ("suite", "method", "size", "field", "note"))


def read_previous(path) -> dict:
    """A previous run's bench.json, checked to be one (a one-line usage error otherwise)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise OptionError(f"{path} is not a readable bench.json ({exc.__class__.__name__})", "--compare") from None
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
        raise OptionError(f"{path} is not a bench.json (it has no rows)", "--compare")
    data["path"] = str(path)
    return data


def compare_runs(previous: dict, rows: list[dict]) -> dict:
    """Match rows by (suite, method, size, field, note); time ratios new/old, flagged beyond the noise band."""
    suites = {r["suite"] for r in rows}
    old = {row_key(r): r for r in previous["rows"] if isinstance(r, dict) and r.get("suite") in suites}
    matched, faster, slower, error_changed, too_short = 0, [], [], [], 0
    for r in rows:
        o = old.get(row_key(r))
        if o is None:
            continue
        matched += 1
        t_new, t_old = time_of(r), time_of(o)
        if t_new and t_old:
            ratio = t_new / t_old
            item = {"key": row_key(r), "old_s": t_old, "new_s": t_new, "ratio": round(ratio, 3)}
            if max(t_new, t_old) < SHORTEST_JUDGED_S:
                too_short += 1
            elif ratio > NOISE_BAND:
                slower.append(item)
            elif ratio < 1 / NOISE_BAND:
                faster.append(item)
        e_new, e_old = r.get("error"), o.get("error")
        if isinstance(e_new, (int, float)) and isinstance(e_old, (int, float)):
            if not math.isclose(e_new, e_old, rel_tol=0.01, abs_tol=1e-9):
                error_changed.append({"key": row_key(r), "old": e_old, "new": e_new})
    new_keys = {row_key(r) for r in rows}
    return {"previous": previous.get("path", ""), "matched": matched, "noise_band": NOISE_BAND,
            "faster": sorted(faster, key=lambda c: c["ratio"]), "slower": sorted(slower, key=lambda c: -c["ratio"]),
            "error_changed": error_changed, "too_short_to_judge": too_short, "only_new": len(new_keys - set(old)),
            "only_old": len(set(old) - new_keys),
            "previous_load": previous.get("machine", {}).get("load_average")}


def compare_text(changes: dict, old_path) -> str:
    band = changes["noise_band"]
    lines = [f"compared with {old_path}: {changes['matched']} rows matched "
             f"({changes['only_new']} new, {changes['only_old']} gone); times new/old, noise band "
             f"{1 / band:.2f}-{band:.2f}x (a shared machine: only changes beyond it are listed; "
             f"{changes.get('too_short_to_judge', 0)} rows under {SHORTEST_JUDGED_S * 1000:g} ms not judged)"]
    for title, items in (("faster", changes["faster"]), ("slower", changes["slower"])):
        lines.append(f"{title}:" + (" none beyond the noise band" if not items else ""))
        lines += [f"  {c['ratio']:.2f}x  {c['old_s']:.4g} s -> {c['new_s']:.4g} s  {c['key']}" for c in items]
    if changes["error_changed"]:
        lines.append("error changed (beyond 1 %):")
        lines += [f"  {_fmt(c['old'])} -> {_fmt(c['new'])}  {c['key']}" for c in changes["error_changed"]]
    else:
        lines.append("errors: unchanged (within 1 %)")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
def write_report(rows: list[dict], curves: list[dict], folder, machine: dict, changes: dict | None = None,
                 quick: bool = False) -> tuple[list[dict], list[str]]:
    """Write every file of the report into ``folder``; return (output infos, the method lines for -v).

    The files are one output set (:mod:`bakekit.io.publish`): they replace an earlier report together, or,
    on an error or a signal, not at all. (The suites run before, outside it: their bakes publish as they go.)
    """
    from bakekit.io.publish import OutputSet

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    outputs = []
    data = {"machine": machine, "quick": quick, "rows": rows, "atlas": curves}
    lines = []
    with OutputSet():
        for name, text in (("bench.csv", table_csv(rows)),
                           ("bench.json", json.dumps(data, indent=2, default=str)),
                           ("bench.md", markdown(rows, curves, machine, changes, quick))):
            write_bytes_atomic(folder / name, text.encode())
            outputs.append({"path": str(folder / name)})
        for suite in dict.fromkeys(r["suite"] for r in rows):
            sel = [r for r in rows if r["suite"] == suite]
            lines += [f"{suite}: {line[2:]}".replace("**", "") for line in method_lines(suite, sel, curves)]
            if chart_points(sel) and _charted(suite):
                path = folder / f"bench-{suite}.png"
                outputs.append({"path": str(path), "points": suite_chart(suite, sel, path, machine)})
        if curves:
            from .atlas import atlas_chart

            path = folder / "atlas.png"
            outputs.append({"path": str(path), "curves": atlas_chart(curves, path, machine)})
    for output in outputs:  # published: every file is in place
        output["bytes"] = Path(output["path"]).stat().st_size
    return outputs, lines
