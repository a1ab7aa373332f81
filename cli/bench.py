"""``bakekit bench [SUITE...]``: every method's speed and accuracy in one table and one chart."""
from __future__ import annotations

import click

from .options import BakeCommand, report_options


@click.command(
    cls=BakeCommand,
    epilog="""Examples:
  bakekit bench --output bench-out
  bakekit bench normal cubemap --quick --output /tmp/bench""",
)
@click.argument("suites", nargs=-1)
@click.option("--output", "-o", "folder", type=click.Path(file_okay=False), default="bench-out", show_default=True,
              help="Folder for bench.csv, bench.json, bench.md and bench.png.")
@click.option("--quick", is_flag=True, help="Small sizes only: a smoke run in seconds, not a measurement.")
@report_options
def command(suites, folder, quick, report):
    """Measure every method of every command against analytic truth and time it.

    SUITES defaults to all of them. Timings are best of a few runs on this machine; the report names the
    machine and its load, since a busy machine inflates them.
    """
    from bakekit.bench import available_suites, machine_description, run_suites
    from bakekit.bench.report import write_report
    from bakekit.errors import OptionError
    from bakekit.summary import BakeSummary

    known = available_suites()
    for s in suites:
        if s not in known:
            raise OptionError(f"unknown suite {s!r}; valid: {', '.join(known)}", "SUITES")
    summary = BakeSummary("bench")
    with summary.timer("bench"):
        rows = run_suites(suites or known, quick=quick, progress=report.progress)
    machine = machine_description()
    summary.outputs.extend(write_report(rows, folder, machine))
    summary.stats.update(rows=len(rows), suites=list(suites or known), quick=quick, machine=machine)
    report.info(f"wrote {len(rows)} rows to {folder}/bench.md, bench.csv, bench.json and the chart bench.png")
    report.finish(summary)
