"""File-to-file functions, one module per command: the only library code that reads or writes files through
:mod:`bakekit.io` and builds :class:`bakekit.summary.BakeSummary` objects (docs/ARCHITECTURE.md)."""
