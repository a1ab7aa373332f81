"""What a bake did, for the command line's ``--json`` and ``--verbose`` and for scripts.

Every file-to-file bake function returns a :class:`BakeSummary`: the files it read and wrote, the
choices it made (method, model, filter), statistics (misses, folded texels, errors), timings in seconds
and the warnings a user should see. The library never prints; the CLI decides what to show.
"""
from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field


@dataclass
class BakeSummary:
    command: str
    inputs: list[str] = field(default_factory=list)
    outputs: list[dict] = field(default_factory=list)
    choices: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    cache: str | None = None  # "hit" or "miss" under --cache; None (and absent from to_dict) otherwise

    @contextlib.contextmanager
    def timer(self, name: str):
        """Add the seconds spent in the ``with`` block to ``timings[name]``."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = round(self.timings.get(name, 0.0) + time.perf_counter() - start, 6)

    def warn(self, message: str) -> None:
        """Something the user should fix or know is off (shown unless ``--quiet``)."""
        self.warnings.append(message)

    def note(self, message: str) -> None:
        """A choice the user asked bakekit to make and report (``--model auto``): shown unless ``--quiet``."""
        self.notes.append(message)

    def add_input(self, path) -> None:
        if str(path) not in self.inputs:
            self.inputs.append(str(path))

    def to_dict(self) -> dict:
        return {
            "command": self.command,
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "choices": dict(self.choices),
            "stats": dict(self.stats),
            "timings": dict(self.timings),
            "warnings": list(self.warnings),
            "notes": list(self.notes),
        } | ({"cache": self.cache} if self.cache is not None else {})
