"""``bakekit bench``: every method's speed and accuracy against analytic truth, a stability atlas, peers.

This package is part of the command-line front end (installed as ``bakekit_cli.bench``), not of the
``bakekit`` library: it spawns the CLI for whole-process timings and draws charts with matplotlib (the
``bench`` extra). It uses only public names of ``bakekit``.

Layout::

    __init__.py   the suite registry (below) and ``run_suites``
    command_line.py  the click command ``bakekit bench``
    harness.py    timing (best of N), whole-process runs with their own peak memory, the machine described
    report.py     bench.md (one small table per suite), bench.csv/json, per-suite Pareto charts, --compare
    atlas.py      the stability atlas: curves, tolerance crossings, their figure
    peers.py      the same jobs through OpenCV, py360convert and Filament's cmgen, when installed
    <suite>.py    one module per suite

**Adding a suite** (for example ``ibl``, ``mips``): write ``cli/bench/<name>.py`` with

* ``run(quick: bool = False) -> list[dict]``: rows with the shared keys ``suite``, ``method``, ``size``,
  ``compute_s`` (seconds, or None), ``encode_s``, ``mpix`` (megapixels or mega-items processed),
  ``error``, ``error_unit``, and any keys of its own;
* optionally ``COLUMNS``: the extra keys its bench.md table shows (default: the keys its rows have);
* optionally ``atlas(quick: bool = False) -> list[dict]``: stability curves, see :mod:`.atlas`;

then add one line ``"<name>": "<one-line description>"`` to :data:`SUITES`. ``--quick`` must keep the
whole run within 60 s on the 2-core machine, so a suite's quick path should take a few seconds.
Speed targets are checked here, never by timed tests.
"""
from __future__ import annotations

import importlib

# name -> what the suite measures. A suite is the module bakekit_cli.bench.<name> (see the docstring).
SUITES: dict[str, str] = {
    "normal": "height -> normal: every derivative method, quantisation, 8-bit terracing",
    "bump": "analytic bump: exact, Blinn, height-map pipelines, on a torus",
    "tangents": "MikkTSpace tangents up to 1M triangles",
    "mesh": "high -> low ray-cast bake of a displaced sphere",
    "lightvec": "per-vertex against per-texel light vectors; preview speed",
    "cubemap": "panorama -> cube faces, every filter; scene capture",
    "compare": "bakekit compare and bakekit run, whole process",
    "ibl": "bakekit ibl: every level and method against brute force, LUT, SH; cmgen side by side",
    "cluster": "bakekit run --cluster local:2 overhead and speed-up; a re-run with --cache",
    "peers": "the same jobs through OpenCV, py360convert and cmgen, when installed",
    "mips": "normal map -> full mip chain as RG8/BC5 KTX2, whole process; BC5's added error; vMF roughness",
    "meshio": "mesh readers: the 517k-triangle sphere as OBJ, PLY, GLB, bakekit against trimesh",
}


def suite_module(name: str):
    """The module of suite ``name`` (``bakekit_cli.bench.<name>``)."""
    return importlib.import_module(f"{__name__}.{name}")


def run_suites(names, quick: bool = False, progress=None, atlas: bool = True) -> tuple[list[dict], list[dict]]:
    """Run the named suites; return ``(rows, atlas curves)``.

    ``progress(fraction)`` is called after each suite. A suite's ``atlas`` runs when it has one and
    ``atlas`` is true.
    """
    names = list(names)
    rows: list[dict] = []
    curves: list[dict] = []
    for i, name in enumerate(names):
        module = suite_module(name)
        rows.extend(module.run(quick=quick))
        if atlas and hasattr(module, "atlas"):
            curves.extend(module.atlas(quick=quick))
        if progress:
            progress((i + 1) / len(names))
    return rows, curves


def __getattr__(name):
    # the click command loads with `bakekit bench` only, so importing a suite does not import click
    if name == "command":
        from .command_line import command

        return command
    raise AttributeError(name)
