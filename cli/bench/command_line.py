"""``bakekit bench [SUITE...]``: speed against accuracy per suite, a stability atlas, peers, and --compare."""
from __future__ import annotations

import click

from ..options import BakeCommand
from ..report import Reporter

from . import SUITES

INSTALL_BENCH = "pip install 'bakekit[bench]'"


@click.command(
    cls=BakeCommand,
    epilog="""Examples:
  bakekit bench --quick --output /tmp/bench
  bakekit bench normal cubemap --output bench-new --compare bench-out/bench.json""",
)
@click.argument("suites", nargs=-1)
@click.option("--output", "-o", "folder", type=click.Path(file_okay=False), default="bench-out", show_default=True,
              help="Folder for bench.md, bench.csv, bench.json, the per-suite charts and the atlas.")
@click.option("--quick", is_flag=True, help="Small sizes only: a smoke run within a minute, not a measurement.")
@click.option("--compare", "old_json", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A bench.json of an earlier run: say what got faster or slower (beyond the noise band).")
@click.option("-v", "--verbose", is_flag=True, help="Say each suite's lines and the atlas's crossings.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def command(suites, folder, quick, old_json, verbose, quiet, as_json):
    """Measure every method of every command against analytic truth and time it.

    SUITES defaults to all of them: {suites}. Timings are best of a few runs on this machine; the report names the
    machine and its load, since a busy machine inflates them. Each suite's failure conditions are
    charted in the stability atlas (atlas.png, and its section of bench.md).
    """
    ctx = click.get_current_context()
    report = Reporter(ctx.command_path, as_json=as_json, quiet=quiet, verbose=verbose)
    from bakekit.errors import OptionError

    try:
        import matplotlib  # noqa: F401  (the charts need it; checked before any work is done)
    except ImportError:
        raise OptionError(f"needs matplotlib for its charts: {INSTALL_BENCH}") from None

    from bakekit.summary import BakeSummary

    from . import run_suites
    from .harness import machine_description
    from .report import compare_runs, compare_text, read_previous, write_report

    for s in suites:
        if s not in SUITES:
            raise OptionError(f"unknown suite {s!r}; valid: {', '.join(SUITES)}", "SUITES")
    previous = read_previous(old_json) if old_json else None  # a bad file fails before the run
    names = list(dict.fromkeys(suites)) or list(SUITES)
    summary = BakeSummary("bench")
    with summary.timer("bench"):
        rows, curves = run_suites(names, quick=quick, progress=report.progress)
    machine = machine_description()
    changes = compare_runs(previous, rows) if previous else None
    outputs, lines = write_report(rows, curves, folder, machine, changes=changes, quick=quick)
    summary.outputs.extend(outputs)
    summary.stats.update(rows=len(rows), atlas_curves=len(curves), suites=names, quick=quick, machine=machine)
    for row in rows:
        if row.get("skipped"):
            summary.note(row["skipped"])
    if changes is not None:
        summary.stats["compare"] = changes
    if old_json:
        summary.add_input(old_json)
    for line in lines:
        report.info(line)
    report.end_progress()
    if changes is not None and not as_json and not quiet:
        click.echo(compare_text(changes, old_json))
    report.info(f"wrote {len(rows)} rows and {len(curves)} atlas curves to {folder}/bench.md")
    report.finish(summary)


command.help = command.help.format(suites=", ".join(SUITES))
