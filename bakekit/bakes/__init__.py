"""File-to-file bakes: the only library code that reads and writes files and builds a BakeSummary."""
