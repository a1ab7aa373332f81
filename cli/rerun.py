"""An unchanged ``bakekit run RECIPE --cache DIR``: every entry restored from the cache, no bake imported.

A full ``bakekit run`` with ``--cache`` leaves the recipe's *plan* in the cache (:func:`store_plan`, under
the hash of bakekit's version and the recipe's bytes; :mod:`bakekit.io.cache`): each entry's argument
words, declared files and, per entry, the command keys it had with the hashes of the inputs those keys
hashed. :func:`all_hits` is what the console script tries first for ``run ... --cache``: it reads the
plan, hashes each input once (SHA-256, the cache's hash), takes the command key whose hashes match,
checks the cache entry exactly as the command would (its stored hash, every file it read; the hash of
every blob it copies, and of every output already in place, by the memo or by reading it) and restores the outputs through the one publish step, each entry as one set, in dependency order.
It imports neither click nor numpy nor OpenImageIO nor any bake, and the cache's digest memo
(:class:`bakekit.io.cache.DigestMemo`) stands for files unchanged since they were hashed, so an unchanged
re-run costs a ``stat`` per input and output, the checks of its cache entries and the copying of outputs
that are not in place; ``--json``, ``-v``, ``-q`` and ``--depfile`` say and write what the full run would.
The process then ends without the interpreter's teardown (:func:`bakekit_cli.main._exit_now`).

Anything it does not know for sure hands over to the full run, which then does everything itself: words
it does not parse (any option but ``--cache``, ``--jobs``, ``--json``, ``-q``, ``-v``, ``--depfile``; so
``--cluster``, ``--ship`` and ``--max-pixels`` always take the full run), no plan, a changed recipe or
bakekit, one miss, a corrupt entry, a missing output folder, any error. Entries restored before the miss
are complete (each published as a set); the full run restores them again, as hits.
"""
from __future__ import annotations

import json
import os
import sys
import time

PLAN_FORMAT = 1
KEYS_PER_ENTRY = 8  # command keys remembered per entry (inputs switching between a few states: branches)
_WITH_VALUE = {"--cache": "cache", "--jobs": "jobs", "-j": "jobs", "--depfile": "depfile"}
_FLAGS = {"--json": "as_json", "-q": "quiet", "--quiet": "quiet", "-v": "verbose", "--verbose": "verbose"}
_PROG = "bakekit run"


def parse_words(args: list[str]) -> dict | None:
    """The options of ``run RECIPE ...`` as click would read them, or None for anything else (the full run
    then parses, and reports, the words)."""
    if args[:1] != ["run"]:
        return None
    opts = {"recipe": None, "cache": None, "jobs": None, "as_json": False, "quiet": False, "verbose": False,
            "depfile": None}
    words = args[1:]
    i = 0
    while i < len(words):
        word = words[i]
        if word in _FLAGS:
            opts[_FLAGS[word]] = True
        elif word in _WITH_VALUE:
            if i + 1 >= len(words):
                return None
            opts[_WITH_VALUE[word]] = words[i + 1]
            i += 1
        elif word.startswith("--") and word.partition("=")[0] in _WITH_VALUE:
            name, _, value = word.partition("=")
            opts[_WITH_VALUE[name]] = value
        elif word.startswith("-") or opts["recipe"] is not None:
            return None
        else:
            opts["recipe"] = word
        i += 1
    if not opts["recipe"] or not opts["cache"] or opts["depfile"] == "":
        return None
    if opts["jobs"] is not None:
        if not opts["jobs"].isdigit() or int(opts["jobs"]) < 1:
            return None
        opts["jobs"] = int(opts["jobs"])
    return opts


class _NotAllHits(Exception):
    """Hand over to the full run."""


def all_hits(args: list[str]) -> int | None:
    """Restore every entry of ``bakekit ARGS`` (``run RECIPE --cache DIR ...``) from the cache and report
    as the full run would; the exit code, or None when the full run must do it (see the module)."""
    opts = parse_words(args)
    if opts is None:
        return None
    restored: list = []
    try:
        from .main import _signals_as_interrupts

        with _signals_as_interrupts():
            return _restore(opts, restored)
    except KeyboardInterrupt as exc:  # SIGINT, SIGTERM, SIGHUP: each restored entry is complete
        import signal

        signum = getattr(exc, "signum", signal.SIGINT)
        by = "" if signum == signal.SIGINT else f" by {signal.Signals(signum).name}"
        total = restored[0] if restored else 0
        done = len(restored) - 1 if restored else 0
        print(f"{_PROG}: error: interrupted{by}; {done} of {total} entries had finished (their outputs are "
              "complete), the others wrote nothing", file=sys.stderr)
        return 128 + signum
    except Exception:  # noqa: BLE001 - any doubt (a miss, damage, an error of any kind) goes to the full run
        return None  # the full run does it all, and says what is wrong if anything is


class _Planned:
    """One entry of the plan (the words and files of a :class:`bakekit.recipe.Entry`, without importing
    the recipe module's dataclasses)."""

    def __init__(self, p: dict, base: str):
        self.index, self.name, self.command = int(p["index"]), str(p["name"]), str(p["command"])
        self.argv, self.inputs, self.outputs = list(p["argv"]), list(p["inputs"]), list(p["outputs"])
        self.after = [int(i) for i in p["after"]]
        self.cache_option = bool(p["cache_option"])
        self.keys = list(p["keys"])
        self.output_keys = [_resolve(base, o) for o in self.outputs]
        self.links = [_linked(base, k) for k in [*(_resolve(base, i) for i in self.inputs), *self.output_keys]]
        self.planned_links = list(p["links"])

    @property
    def label(self) -> str:
        return f'entry {self.index} ("{self.name}")'


_REAL: dict[str, str] = {}  # realpath within one re-run (a file is resolved up to four times; emptied per run)


def _realpath(path: str) -> str:
    real = _REAL.get(path)
    if real is None:
        real = _REAL[path] = os.path.realpath(path)
    return real


def _resolve(base: str, path: str) -> str:
    """As :func:`bakekit.recipe._resolve`: the real path of a recipe path."""
    return _realpath(os.path.join(base, os.path.expanduser(path)))


def _linked(base: str, real: str) -> str:
    """A resolved path relative to the recipe's real folder: two entries' files are linked (one reads what
    the other writes) the same way wherever the recipe's folder is, exactly when these are the same."""
    return os.path.relpath(real, _realpath(base))


def _restore(opts: dict, restored: list) -> int:
    from bakekit import __version__
    from bakekit.io.cache import BakeCache, KnownHashes, hashed, run_key

    t0 = time.perf_counter()
    _REAL.clear()
    recipe = opts["recipe"]
    with open(recipe, "rb") as fh:
        recipe_bytes = fh.read()
    cache = BakeCache(opts["cache"], create=False)
    plan = cache.load_plan(run_key(__version__, recipe_bytes))
    if plan is None or plan.get("format") != PLAN_FORMAT:
        raise _NotAllHits
    base = os.path.dirname(os.path.abspath(recipe))
    by_index = {int(p["index"]): _Planned(p, base) for p in plan["entries"]}
    entries = [by_index[int(i)] for i in plan["order"]]
    if not entries or len(entries) != len(by_index) or any(e.links != e.planned_links for e in entries):
        raise _NotAllHits  # the files resolve otherwise now (a symbolic link changed): plan again
    if opts["depfile"] is not None:
        from bakekit.io.paths import check_outputs

        if os.path.isdir(opts["depfile"]):
            raise _NotAllHits
        check_outputs([opts["depfile"]], [])
    produced = {k for e in entries for k in e.output_keys}
    for e in entries:  # run's own check, up front: every output's folder exists (or another entry writes it)
        if any(not os.path.isdir(os.path.dirname(k)) and os.path.dirname(k) not in produced for k in e.output_keys):
            raise _NotAllHits

    def written_by_the_run(path: str) -> bool:
        real = _realpath(path)
        return any(real == k or real.startswith(k + os.sep) for k in produced)

    probed = {os.path.normpath(os.path.join(base, p)) for e in entries for c in e.keys for p in c["probes"]}
    known = KnownHashes(p for p in probed if not written_by_the_run(p))
    restored.append(len(entries))
    hits: dict[int, list] = {}
    waiting: list[int] = []  # hits found, not yet restored: restored together, as one set
    for e in entries:
        if any(i in waiting for i in e.after):  # it reads another entry's outputs: restore those first
            _publish(cache, hits, waiting, base, restored, recipe)
        t = time.perf_counter()
        key = next((c["key"] for c in e.keys
                    if all(hashed(os.path.normpath(os.path.join(base, p)), known, cache.memo) == d
                           for p, d in c["probes"].items())), None)
        hit = cache.lookup(key, cwd=base, known=known) if key is not None else None
        if hit is None:
            raise _NotAllHits
        hits[e.index] = [hit, time.perf_counter() - t]
        waiting.append(e.index)
    _publish(cache, hits, waiting, base, restored, recipe)
    cache.save_memo()
    total = time.perf_counter() - t0
    _report(opts, entries, hits, base, total)
    return 0


def _publish(cache, hits: dict, waiting: list, base: str, restored: list, recipe: str) -> None:
    """Restore every waiting hit as one set (each entry's share of the time added to its own); an output
    older than the recipe or its entry's inputs has its time set to now, as the full run does."""
    if not waiting:
        return
    t = time.perf_counter()
    try:
        cache.restore([(hits[i][0], base) for i in waiting], newer_than=(recipe,))
    except KeyboardInterrupt as exc:
        if getattr(exc, "published", False):  # the signal came inside the final step: these are complete
            restored.extend(waiting)
        raise
    share = (time.perf_counter() - t) / len(waiting)
    for i in waiting:
        hits[i][1] += share
        restored.append(i)
    waiting.clear()


def _report(opts: dict, entries, hits: dict, base: str, total: float) -> None:
    """What ``bakekit run`` prints and writes at its end (:class:`bakekit_cli.report.Reporter`'s ``finish``)
    for the same run: ``--json`` on stdout, ``-v`` on stderr, the depfile. The summary is
    :meth:`bakekit.summary.BakeSummary.to_dict`'s dictionary, built here without the dataclass (see
    :class:`bakekit.io.cache.CachedOutput`); a test compares the two runs' JSON."""
    if opts["jobs"] is not None:
        jobs = opts["jobs"]
    else:
        from bakekit.parallel import available_cpus

        jobs = available_cpus()
    cache_dir = os.path.abspath(opts["cache"])
    inputs, outputs = [opts["recipe"]], []
    produced = {_realpath(os.path.join(base, o)) for e in entries for o in e.outputs}
    details = []
    verbose = opts["verbose"] and not opts["quiet"]
    for e in entries:
        hit, seconds = hits[e.index]
        entry_summary = dict(hit.summary)
        entry_summary["cache"] = "hit"
        entry_summary["timings"] = {}
        argv = e.argv + (["--cache", cache_dir] if e.cache_option else [])
        details.append({"index": e.index, "name": e.name, "command": e.command, "argv": argv, "exit_code": 0,
                        "seconds": round(seconds, 6), "summary": entry_summary, "cache": "hit"})
        for out in entry_summary.get("outputs", []):
            outputs.append({**out, "path": _rel(base, out["path"])})
        for path in entry_summary.get("inputs", []):
            if _realpath(os.path.join(base, path)) not in produced and _rel(base, path) not in inputs:
                inputs.append(_rel(base, path))
        if verbose:
            print(f"{_PROG}: {e.label}: done in {seconds:.2f} s", file=sys.stderr)
    summary = {"command": "run", "inputs": inputs, "outputs": outputs,
               "choices": {"jobs": jobs, "entries": len(entries), "order": [e.index for e in entries]},
               "stats": {"failed": 0, "skipped": 0, "cache_hits": len(entries), "cache_misses": 0},
               "timings": {"total": round(total, 6)}, "warnings": [], "notes": [], "entries": details}
    if opts["depfile"] is not None:
        from bakekit.io.paths import check_depfile, write_depfile
        from bakekit.io.publish import OutputSet

        paths = [o["path"] for o in outputs]
        check_depfile(opts["depfile"], paths, inputs)
        with OutputSet():
            write_depfile(opts["depfile"], paths, inputs)
    if opts["as_json"]:
        print(json.dumps(summary, indent=2, sort_keys=False), flush=True)
    elif verbose:
        for key, value in [*summary["choices"].items(), *summary["stats"].items()]:
            print(f"{_PROG}: {key}: {value}", file=sys.stderr)
        for out in outputs:
            dims = f" {out['width']}x{out['height']}" if "width" in out else ""
            depth = f" {out['depth']}" if "depth" in out else ""
            print(f"{_PROG}: wrote {out['path']}{dims}{depth} ({out.get('bytes', '?')} bytes)", file=sys.stderr)
        print(f"{_PROG}: time: " + ", ".join(f"{k} {v:.3f} s" for k, v in summary["timings"].items()),
              file=sys.stderr)


def _rel(base: str, path: str) -> str:
    full = os.path.normpath(os.path.join(base, path))
    try:
        rel = os.path.relpath(full)
    except ValueError:
        return full
    return rel if not rel.startswith("..") else full


# ---------------------------------------------------------------------------------------------------
# Writing the plan (at the end of a full run; run.py)
# ---------------------------------------------------------------------------------------------------
def store_plan(cache, recipe_bytes: bytes, base: str, entries, argv_before_cache: dict, cache_option: dict,
               keys: dict) -> None:
    """Keep the recipe's plan in ``cache`` (a :class:`bakekit.io.cache.BakeCache`) after a full run in which
    every entry succeeded: ``argv_before_cache[index]`` each entry's words before run added ``--cache``,
    ``cache_option[index]`` whether it did, ``keys[index]`` the ``(command key, probes)`` its look-up used;
    ``entries`` (:class:`bakekit.recipe.Entry`) in the order run ran them, ``base`` the recipe's folder.
    The command keys of earlier runs with other inputs are kept too (up to :data:`KEYS_PER_ENTRY`)."""
    from bakekit import __version__
    from bakekit.io.cache import run_key

    key = run_key(__version__, recipe_bytes)
    old = cache.load_plan(key) or {}
    old_keys = {(p.get("index"), p.get("command"), tuple(p.get("argv", ()))): p.get("keys", [])
                for p in old.get("entries", []) if isinstance(p, dict)} if old.get("format") == PLAN_FORMAT else {}
    planned = []
    for e in sorted(entries, key=lambda x: x.index):
        command_key, probes = keys[e.index]
        newest = {"key": command_key, "probes": dict(sorted(probes.items()))}
        earlier = [c for c in old_keys.get((e.index, e.command, tuple(argv_before_cache[e.index])), [])
                   if isinstance(c, dict) and c != newest]
        planned.append({"index": e.index, "name": e.name, "command": e.command,
                        "argv": list(argv_before_cache[e.index]), "cache_option": bool(cache_option[e.index]),
                        "inputs": list(e.inputs), "outputs": list(e.outputs), "after": sorted(e.after),
                        "links": [_linked(base, k) for k in [*e.input_keys, *e.output_keys]],
                        "keys": [newest, *earlier][:KEYS_PER_ENTRY]})
    cache.store_plan(key, {"format": PLAN_FORMAT, "entries": planned, "order": [e.index for e in entries]})
