"""Recipes: several bakes in one TOML file, validated up front, ordered by their files, run in parallel.

A recipe is an array of ``[[bake]]`` tables; each holds one command's options::

    [[bake]]
    name = "rock"            # optional; errors say 'entry 1 ("rock")'
    command = "normal"
    input = "rock-height.png"  # the command's positional argument (by its name, or "input")
    output = "out/rock-normal.png"
    strength = 4
    y-down = true            # or y_down

Relative paths are relative to the recipe's folder (so a recipe works from any current directory).
When one entry reads a file another writes (or a file inside a folder another writes), it runs after it;
a cycle is refused. Two entries writing one file are refused.

This module knows nothing of the command-line framework: the caller describes each command as a
:class:`CommandSpec` (what keys it takes, how a value becomes argument words, which keys name files it
reads or writes) and gives :func:`run_entries` a picklable ``execute(command, argv, cwd)`` that runs one.
Every validation error is an :class:`OptionError` naming the recipe, the entry (index and name) and the
key. Entries whose files do not depend on each other run in separate worker processes; each entry runs
the same argument words whatever the number of jobs, so the outputs are the same bytes.
"""
from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BakeError, OptionError

RESERVED_KEYS = ("command", "name")
INTERRUPTED_CODES = (130, 143, 129)  # an entry stopped by SIGINT, SIGTERM or SIGHUP (128 + the signal)
ROLES = ("input", "output", "value")


@dataclass(frozen=True)
class ParamSpec:
    """One key a command takes.

    ``convert(value) -> list[str]`` turns the TOML value into the command's argument words (for an
    option, including the flag) or raises ``ValueError`` with a message about the type or value.
    ``role``: ``"input"`` (a file it reads), ``"output"`` (a file or folder it writes) or ``"value"``.
    ``positional`` arguments come first, in ``order``.
    """

    name: str
    convert: Callable[[object], list[str]]
    role: str = "value"
    positional: bool = False
    required: bool = False
    order: int = 0


@dataclass
class CommandSpec:
    name: str
    params: dict[str, ParamSpec]
    aliases: dict[str, str] = field(default_factory=dict)  # recipe key -> param name
    reserved: tuple[str, ...] = ()  # keys the recipe may not set (run decides them)

    def key_to_param(self, key: str) -> str | None:
        if key in self.aliases:
            return self.aliases[key]
        k = key.replace("-", "_")
        return k if k in self.params else self.aliases.get(k)

    def valid_keys(self) -> list[str]:
        keys = {k for k in self.aliases if not k.startswith("_")}
        keys.update(n.replace("_", "-") for n in self.params)
        return sorted(keys - set(self.reserved))


@dataclass
class Entry:
    """One validated bake: ``argv`` is what follows ``bakekit COMMAND``; paths as written in the recipe."""

    index: int  # 1-based, as the user counts
    name: str
    command: str
    argv: list[str]
    inputs: list[str]
    outputs: list[str]
    input_keys: list[str] = field(default_factory=list)
    output_keys: list[str] = field(default_factory=list)
    after: set[int] = field(default_factory=set)  # indices this entry waits for

    @property
    def label(self) -> str:
        return f'entry {self.index} ("{self.name}")'


@dataclass
class EntryResult:
    index: int
    exit_code: int  # the command's exit code; -1: not run (an entry it waits for failed)
    stdout: str = ""
    stderr: str = ""
    seconds: float = 0.0
    skipped_because: int | None = None


# ---------------------------------------------------------------------------------------------------
# Loading and validating
# ---------------------------------------------------------------------------------------------------
def load_recipe(path: str | os.PathLike) -> list[dict]:
    """The ``[[bake]]`` tables of the TOML file ``path`` (an :class:`OptionError` naming what is wrong)."""
    import tomllib

    p = Path(path)
    if p.is_dir():
        raise BakeError(f"{p}: is a directory, expected a TOML recipe")
    try:
        data = tomllib.loads(p.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise BakeError(f"{p}: no such file") from None
    except PermissionError:
        raise BakeError(f"{p}: permission denied") from None
    except UnicodeDecodeError as exc:
        raise OptionError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise OptionError(f"{p}: not valid TOML: {exc}") from None
    extra = sorted(set(data) - {"bake"})
    if extra:
        raise OptionError(f"{p}: unknown top-level key {extra[0]!r}; a recipe is a list of [[bake]] tables")
    bakes = data.get("bake")
    if not isinstance(bakes, list) or not bakes:
        raise OptionError(f"{p}: no [[bake]] entries")
    for i, b in enumerate(bakes, 1):
        if not isinstance(b, dict):
            raise OptionError(f"{p}: entry {i}: 'bake' must be an array of tables [[bake]]")
    return bakes


def plan_entries(recipe_path: str | os.PathLike, tables: list[dict],
                 specs: Callable[[str], CommandSpec | None], commands: list[str]) -> list[Entry]:
    """Validate every table and return the entries in an order that respects their files.

    ``specs(name)`` describes a command (None: not a command here); ``commands`` lists the valid names.
    Raises :class:`OptionError` for the first problem, naming the entry and key, with how many more
    problems there are.
    """
    base = Path(recipe_path).resolve().parent
    problems: list[str] = []
    entries: list[Entry] = []
    where = str(recipe_path)
    for index, table in enumerate(tables, 1):
        name = table.get("name")
        label_name = name if isinstance(name, str) and name else None
        command = table.get("command")
        provisional = f'entry {index}' + (f' ("{label_name}")' if label_name else "")
        if name is not None and not (isinstance(name, str) and name):
            problems.append(f"{provisional}: key 'name': expected a non-empty string, got {_show(name)}")
        if command is None:
            problems.append(f"{provisional}: missing key 'command' (one of {', '.join(commands)})")
            continue
        spec = specs(command) if isinstance(command, str) else None
        if spec is None:
            hint = _did_you_mean(str(command), commands)
            problems.append(f"{provisional}: key 'command': unknown command {_show(command)}{hint}; "
                            f"valid: {', '.join(commands)}")
            continue
        entry, entry_problems = _build_entry(index, label_name, spec, table, base)
        problems.extend(entry_problems)
        if entry is not None:
            entries.append(entry)
    if not problems:
        problems.extend(_link(entries))
    if problems:
        more = f" (and {len(problems) - 1} more problem{'s' if len(problems) > 2 else ''})" if len(problems) > 1 else ""
        raise OptionError(f"{where}: {problems[0]}{more}")
    return _topological(entries, where)


def _build_entry(index: int, name: str | None, spec: CommandSpec, table: dict, base: Path):
    problems: list[str] = []
    label = f'entry {index} ("{name}")' if name else f"entry {index}"
    given: dict[str, tuple[str, object]] = {}
    for key, value in table.items():
        if key in RESERVED_KEYS:
            continue
        pname = spec.key_to_param(key)
        if pname is None or key.replace("-", "_") in spec.reserved or key in spec.reserved:
            why = "is set by bakekit run itself" if (key in spec.reserved or key.replace("-", "_") in spec.reserved) \
                else f"unknown key for bakekit {spec.name}{_did_you_mean(key, spec.valid_keys())}"
            problems.append(f"{label}: key {key!r}: {why}")
            continue
        if pname in given:
            problems.append(f"{label}: key {key!r}: the same option as key {given[pname][0]!r}")
            continue
        given[pname] = (key, value)
    for pname, p in spec.params.items():
        if p.required and pname not in given:
            key = pname.replace("_", "-")
            alias = next((k for k, v in spec.aliases.items() if v == pname and not k.startswith("_")), None)
            problems.append(f"{label}: missing required key {key!r}" + (f" (or {alias!r})" if alias and alias != key else ""))
    positional: list[tuple[int, list[str]]] = []
    options: list[str] = []
    inputs, outputs, in_keys, out_keys = [], [], [], []
    for pname, (key, value) in given.items():
        p = spec.params[pname]
        try:
            words = p.convert(value)
        except ValueError as exc:
            problems.append(f"{label}: key {key!r}: {exc}")
            continue
        if p.positional:
            positional.append((p.order, words))
        else:
            options.extend(words)
        if p.role in ("input", "output"):
            paths = value if isinstance(value, list) else [value]
            for path in paths:
                if not isinstance(path, str) or not path:
                    continue
                resolved = _resolve(base, path)
                (inputs if p.role == "input" else outputs).append(path)
                (in_keys if p.role == "input" else out_keys).append(resolved)
    if problems:
        return None, problems
    for out, okey in zip(outputs, out_keys):
        if okey in in_keys:
            problems.append(f"{label}: output {out!r} is also one of its inputs")
    if len(set(out_keys)) != len(out_keys):
        problems.append(f"{label}: names one output file twice")
    argv = [w for _, words in sorted(positional, key=lambda t: t[0]) for w in words] + options
    entry = Entry(index, name or _default_name(spec.name, outputs), spec.name, argv, inputs, outputs, in_keys, out_keys)
    return (None if problems else entry), problems


def _default_name(command: str, outputs: list[str]) -> str:
    return f"{command} {outputs[0]}" if outputs else command


def _resolve(base: Path, path: str) -> str:
    return os.path.realpath(os.path.join(base, os.path.expanduser(path)))


def _link(entries: list[Entry]) -> list[str]:
    """Fill ``after`` from the files; refuse two entries writing one file."""
    problems = []
    writer: dict[str, Entry] = {}
    for e in entries:
        for out, key in zip(e.outputs, e.output_keys):
            if key in writer and writer[key] is not e:
                w = writer[key]
                problems.append(f"{e.label}: output {out!r} is also the output of {w.label}")
            writer.setdefault(key, e)
    if problems:
        return problems
    for e in entries:
        for key in e.input_keys:
            w = writer.get(key)
            parent = os.path.dirname(key)
            while w is None and parent and parent != key:  # inside a folder another entry writes (cube faces)?
                w = writer.get(parent)
                key, parent = parent, os.path.dirname(parent)
            if w is not None and w is not e:
                e.after.add(w.index)
    return problems


def _topological(entries: list[Entry], where: str) -> list[Entry]:
    """Entries in recipe order, except that each comes after the entries it reads from (Kahn's)."""
    by_index = {e.index: e for e in entries}
    done: set[int] = set()
    ordered: list[Entry] = []
    remaining = list(entries)
    while remaining:
        ready = [e for e in remaining if e.after <= done]
        if not ready:
            cycle = _find_cycle(remaining, by_index)
            raise OptionError(f"{where}: entries depend on each other in a cycle: "
                              + " -> ".join(by_index[i].label for i in cycle))
        for e in ready:
            ordered.append(e)
            done.add(e.index)
        remaining = [e for e in remaining if e.index not in done]
    return ordered


def _find_cycle(remaining: list[Entry], by_index: dict[int, Entry]) -> list[int]:
    left = {e.index for e in remaining}
    start = min(left)
    path, seen = [start], {start: 0}
    while True:
        nxt = min(i for i in by_index[path[-1]].after if i in left)
        if nxt in seen:
            return path[seen[nxt]:] + [nxt]
        seen[nxt] = len(path)
        path.append(nxt)


def _did_you_mean(word: str, options: list[str]) -> str:
    import difflib

    close = difflib.get_close_matches(word, options, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _show(value) -> str:
    return repr(value) if not isinstance(value, (dict, list)) else type(value).__name__


# ---------------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------------
def run_entries(entries: list[Entry], cwd: str, execute, jobs: int = 1, pool_factory=None,
                on_result: Callable[[Entry, EntryResult], None] | None = None,
                always_pool: bool = False) -> list[EntryResult]:
    """Run the entries, at most ``jobs`` at a time, each after the entries it reads from.

    ``execute(command, argv, cwd) -> (exit_code, stdout, stderr)`` runs one entry; with ``jobs`` > 1
    it runs in the executor ``pool_factory(workers)`` returns (worker processes), so it must be
    picklable. An entry that fails does not stop the others, but the entries that read its outputs are
    not run (``exit_code`` -1). A ``KeyboardInterrupt`` (SIGINT, or SIGTERM/SIGHUP raised as one), or an
    entry that exits interrupted (:data:`INTERRUPTED_CODES`), stops scheduling, interrupts the running
    entries (they discard their outputs) and re-raises ``KeyboardInterrupt`` with the results so far in
    its ``results`` attribute and the exit code to use (130, 143 or 129) in ``exit_code``. ``always_pool`` runs even one entry in the pool (a cluster).
    """
    from concurrent.futures import FIRST_COMPLETED, Future, wait  # here: planning alone needs neither
    from concurrent.futures.process import BrokenProcessPool

    by_index = {e.index: e for e in entries}
    results: dict[int, EntryResult] = {}
    failed: set[int] = set()
    order = [e.index for e in entries]

    def finished(res: EntryResult) -> None:
        results[res.index] = res
        if res.exit_code != 0:
            failed.add(res.index)
        if on_result is not None:
            on_result(by_index[res.index], res)

    def blocked_by(e: Entry) -> int | None:
        return next((i for i in sorted(e.after) if i in failed), None)

    interrupted = False
    code_of_interrupt = [130]

    def note_interrupt(exc: BaseException | None = None, code: int | None = None) -> None:
        signum = getattr(exc, "signum", None)
        code_of_interrupt[0] = code if code is not None else (128 + signum if signum else 130)

    if not always_pool and (jobs <= 1 or len(entries) == 1):
        for i in order:
            e = by_index[i]
            if interrupted:
                break
            why = blocked_by(e)
            if why is not None:
                finished(EntryResult(i, -1, skipped_because=why))
                continue
            t0 = time.perf_counter()
            try:
                code, out, err = execute(e.command, e.argv, cwd)
            except KeyboardInterrupt as exc:
                note_interrupt(exc)
                code, out, err = code_of_interrupt[0], "", ""
            finished(EntryResult(i, code, out, err, round(time.perf_counter() - t0, 6)))
            if code in INTERRUPTED_CODES:
                interrupted = True
                note_interrupt(code=code)
    else:
        pool = pool_factory(min(jobs, len(entries)))
        running: dict[Future, tuple[int, float]] = {}
        pending = list(order)
        try:
            while pending or running:
                if not interrupted:
                    for i in list(pending):
                        if len(running) >= jobs and not failed:
                            break  # no room, and nothing to skip: the rest waits for the next round
                        e = by_index[i]
                        why = blocked_by(e)
                        if why is not None:
                            pending.remove(i)
                            finished(EntryResult(i, -1, skipped_because=why))
                        elif len(running) < jobs and all(a in results for a in e.after):
                            pending.remove(i)
                            try:
                                running[pool.submit(execute, e.command, e.argv, cwd)] = (i, time.perf_counter())
                            except BrokenProcessPool:  # a worker died (killed, out of memory): no more workers
                                finished(EntryResult(i, 1, stderr=f"bakekit {e.command}: error: not run: a worker "
                                                                  "process died"))
                else:
                    pending.clear()
                if not running:
                    continue
                try:
                    done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                except KeyboardInterrupt as exc:
                    interrupted = True
                    note_interrupt(exc)
                    _interrupt_workers(pool)
                    continue
                for fut in done:
                    i, t0 = running.pop(fut)
                    try:
                        code, out, err = fut.result()
                    except Exception as exc:  # noqa: BLE001 - a worker that died: that entry failed
                        why = "a worker process died" if isinstance(exc, BrokenProcessPool) else str(exc)
                        code, out, err = 1, "", f"bakekit {by_index[i].command}: error: {why}"
                    finished(EntryResult(i, code, out, err, round(time.perf_counter() - t0, 6)))
                    if code in INTERRUPTED_CODES and not interrupted:
                        interrupted = True
                        note_interrupt(code=code)
        except BaseException:  # a signal elsewhere in the loop: the workers stop before we wait for them
            _interrupt_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    ordered = [results[i] for i in order if i in results]
    if interrupted:
        exc = KeyboardInterrupt()
        exc.results = ordered
        exc.exit_code = code_of_interrupt[0]
        raise exc
    return ordered


def _interrupt_workers(pool) -> None:
    """Pass SIGINT on to the worker processes (the signal may have reached only this process); a cluster
    pool cancels its tasks."""
    if hasattr(pool, "interrupt"):
        pool.interrupt()
        return
    for pid in list(getattr(pool, "_processes", {}) or {}):
        try:
            os.kill(pid, signal.SIGINT)
        except OSError:
            pass
