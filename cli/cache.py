"""``--cache DIR`` on every command: restore a bake whose inputs have not changed instead of baking it.

The key and the store are :mod:`bakekit.io.cache`'s; this module turns a click invocation into the key's
normalised words (every file the command reads by its role in the command's recipe declaration, replaced
by the hash of its bytes) and restores or stores the outputs around the command's own function.
"""
from __future__ import annotations

import os

import click

# parameters that change what is printed, never the bytes written
# (``max_pixels`` stays in the key: a bake refused over the limit must not be restored from a bake under it)
NOT_IN_KEY = ("as_json", "quiet", "verbose", "depfile", "cache")


def _roles(command_name: str) -> dict[str, str]:
    from .run import command_spec

    spec = command_spec(command_name)
    return {} if spec is None else {name: p.role for name, p in spec.params.items()}


def _norm_path(value: str, cwd: str | None = None) -> str:
    """``value`` relative to ``cwd`` (default: the current folder), normalised."""
    cwd = cwd or os.getcwd()
    return os.path.normpath(os.path.relpath(os.path.abspath(os.path.join(cwd, value)), cwd))


def key_words(params: dict, roles: dict[str, str], cwd: str | None = None, known: dict | None = None,
              probes: dict | None = None, memo=None) -> tuple[list[str], list[str], list[str]]:
    """``(words, inputs, outputs)``: the normalised words of one invocation (see :mod:`bakekit.io.cache`),
    and the input and output paths it names (relative paths are relative to ``cwd``, default the current
    folder; no ``chdir``, so threads may key entries of different folders at once).

    ``known`` remembers file hashes across calls (:func:`bakekit.io.cache.hashed`), ``memo`` across runs
    (a :class:`bakekit.io.cache.DigestMemo`); ``probes``, if given,
    receives every input path the words hashed (as written) with its hash, ``None`` for a path that is not
    there: the words, hence the key, are the same exactly when these are (a recipe's plan keeps them)."""
    cwd = cwd or os.getcwd()
    from bakekit.io.cache import hashed

    words, inputs, outputs = [], [], []
    for name in sorted(params):
        if name in NOT_IN_KEY:
            continue
        value = params[name]
        role = roles.get(name, "value")
        values = list(value) if isinstance(value, (list, tuple)) and role != "value" else [value]
        if role == "input":
            shown = []
            for v in values:
                if v is None:
                    shown.append("None")
                    continue
                full = os.path.normpath(os.path.join(cwd, str(v)))
                digest = hashed(full, known, memo)  # None: not there
                if probes is not None:
                    probes[str(v)] = digest
                if digest is None:
                    shown.append(f"name:{v}")  # a built-in name (teapot) or a file that is not there
                else:
                    shown.append(f"sha256:{digest}")
                    inputs.append(str(v))
            words.append(f"{name}={shown!r}")
        elif role == "output":
            shown = [None if v is None else _norm_path(str(v), cwd) for v in values]
            outputs.extend(s for s in shown if s is not None)
            words.append(f"{name}={shown!r}")
        else:
            words.append(f"{name}={value!r}")
    return words, inputs, outputs


def _path_values(params: dict):
    for name, value in params.items():
        if name in NOT_IN_KEY or value is None:
            continue
        for v in (value if isinstance(value, (list, tuple)) else [value]):
            if isinstance(v, (str, os.PathLike)):
                yield v


def _outputs_to_store(summary_outputs: list[dict], declared: list[str], cwd: str) -> list[tuple[str, str]]:
    """``(path, kind)`` of what a bake wrote, relative to ``cwd``: an output folder it was given (a cube
    map's faces) as one ``folder`` (restored whole: files no longer in it disappear), other files one by one."""
    folders = [d for d in declared if os.path.isdir(os.path.join(cwd, d))]
    stored = [(d, "folder") for d in folders]
    for o in summary_outputs:
        rel = _norm_path(o["path"], cwd)
        inside = any(rel == d or rel.startswith(d.rstrip("/") + "/") for d in folders)
        if not inside and os.path.isfile(os.path.join(cwd, rel)):
            stored.append((rel, "file"))
    return stored


def _check_cache_place(cache_dir: str, inputs: list[str], outputs: list[str], cwd: str) -> None:
    """Refuse a cache folder that is, or lies inside, a file or folder the bake reads or writes (it would
    change the input's hash, or be replaced with the outputs)."""
    from bakekit.errors import OptionError

    cache = os.path.realpath(os.path.join(cwd, cache_dir))
    for path in [*inputs, *outputs]:
        p = os.path.realpath(os.path.join(cwd, path))
        if cache == p or cache.startswith(p.rstrip("/") + "/"):
            raise OptionError(f"{cache_dir}: the cache may not lie inside {path}, which this bake reads or writes",
                              "cache")


def run_cached(cache_dir: str, report, call):
    """Run ``call()`` (the command's own function) through the cache in ``cache_dir``.

    A hit restores the outputs atomically, writes the depfile and prints the summary the bake printed
    (its ``cache`` field ``hit``); a miss runs the bake and, when it succeeds, stores what it wrote and
    read (``cache``: ``miss``)."""
    from pathlib import Path

    from bakekit import __version__
    from bakekit.io.cache import FORMAT, BakeCache, DigestMemo, command_key, path_sha256
    from bakekit.summary import BakeSummary

    import time

    ctx = click.get_current_context()
    memo = DigestMemo(Path(cache_dir, FORMAT))  # writes nothing until saved: the place is checked first
    words, declared, declared_outputs = key_words(ctx.params, _roles(ctx.info_name), memo=memo)
    _check_cache_place(cache_dir, declared, declared_outputs, os.getcwd())
    cache = BakeCache(cache_dir)
    cache.memo = memo
    key = command_key(__version__, ctx.info_name, words)
    t0 = time.perf_counter()
    hit = cache.lookup(key)
    if hit is not None and not restore_outputs(cache, hit):
        hit = None  # a blob found damaged while restoring: bake it again
    if hit is not None:
        cache.save_memo()
        fields = {k: v for k, v in hit.summary.items() if k in BakeSummary.__dataclass_fields__}
        # the summary in this invocation's spelling of its paths
        spelling = {_norm_path(str(v)): str(v) for v in _path_values(ctx.params)}
        fields["inputs"] = [spelling.get(p, p) for p in fields.get("inputs", [])]
        fields["outputs"] = [{**o, "path": spelling.get(o["path"], o["path"])} for o in fields.get("outputs", [])]
        fields["timings"] = {"restore": round(time.perf_counter() - t0, 6)}  # not the original bake's
        summary = BakeSummary(**fields)
        summary.cache = "hit"
        report.finish(summary)
        return None
    before = {p: path_sha256(p, memo) for p in declared}
    captured = []
    finish = report.finish

    def capture(summary):
        summary.cache = "miss"
        captured.append(summary)
        finish(summary)

    report.finish = capture
    result = call()
    if captured:
        summary = captured[-1]
        reads = {}
        for p in dict.fromkeys([*declared, *summary.inputs]):
            digest = path_sha256(p, memo)  # a file written during the bake has a new identity: hashed again
            if digest is None or (p in before and before[p] != digest):
                return result  # an input changed (or vanished) during the bake: do not store
            reads[_norm_path(p)] = digest
        # paths relative to the current folder, so a hit in another checkout restores into that checkout
        outputs = _outputs_to_store(summary.outputs, declared_outputs, os.getcwd())
        data = summary.to_dict()
        data.pop("cache", None)
        data["inputs"] = [_norm_path(p) for p in data["inputs"]]
        data["outputs"] = [{**o, "path": _norm_path(o["path"])} for o in data["outputs"]]
        cache.store(key, reads, outputs, data)
    cache.save_memo()
    return result


def restore_outputs(cache, hit, cwd: str | None = None, newer_than=()) -> bool:
    """Write a hit's outputs (relative to ``cwd``) as one set through the publish step
    (:meth:`bakekit.io.cache.BakeCache.restore`); False (nothing written) if a blob the lookup had not
    needed to read turns out damaged: the caller bakes instead."""
    from bakekit.io.cache import CacheDamaged

    try:
        cache.restore([(hit, cwd)], newer_than=newer_than)
    except CacheDamaged:
        return False
    return True


# ---------------------------------------------------------------------------------------------------
# The client's cache in `run --cluster --ship` mode: looked up before an entry is sent, filled after
# ---------------------------------------------------------------------------------------------------
class ClientCache:
    """``lookup(command, argv, cwd)`` and ``store(command, argv, cwd, stdout)`` for entries baked elsewhere.

    The words are parsed by the command's own click parameters (as the command would parse them), in
    ``cwd``, so the key is the one the command itself would compute."""

    def __init__(self, cache_dir: str, stable=(), newer_than=()):
        import threading

        from bakekit.io.cache import BakeCache, KnownHashes

        self.cache = BakeCache(cache_dir)
        self.lock = threading.Lock()  # looked up from the submitting thread, filled from Dask's
        # the hashes of inputs no entry writes (``stable``: normalised absolute paths), read once per run
        self.known = KnownHashes(stable)
        self.newer_than = tuple(newer_than)  # the recipe: restored outputs older than it are touched
        self.keys: dict[tuple, tuple[str, dict]] = {}  # (command, argv) -> (command key, probes) looked up

    def _key(self, command: str, argv: list[str], cwd: str, probes: dict | None = None):
        from bakekit import __version__
        from bakekit.io.cache import command_key

        from .main import cli

        cmd = cli.get_command(None, command)
        ctx = cmd.make_context(command, list(argv), resilient_parsing=False)
        words, declared, outputs = key_words(ctx.params, _roles(command), cwd, known=self.known, probes=probes,
                                             memo=self.cache.memo)
        return command_key(__version__, command, words), declared, outputs

    def lookup(self, command: str, argv: list[str], cwd: str):
        """``(0, summary JSON, "")`` after restoring a hit's outputs into ``cwd``, else ``None``. The key
        and its probes stay in ``keys`` (a recipe's plan, :func:`bakekit_cli.rerun.store_plan`)."""
        import json

        with self.lock:
            probes: dict = {}
            key, _, _ = self._key(command, argv, cwd, probes)
            self.keys[(command, tuple(argv))] = (key, probes)
            hit = self.cache.lookup(key, cwd=cwd, known=self.known)
            if hit is None or not restore_outputs(self.cache, hit, cwd, self.newer_than):
                return None
        summary = dict(hit.summary)
        summary["cache"] = "hit"
        summary["timings"] = {}
        return 0, json.dumps(summary, indent=2), ""

    def store(self, command: str, argv: list[str], cwd: str, stdout: str) -> None:
        """Store an entry the worker baked and whose outputs are now written in ``cwd``."""
        import json

        from bakekit.io.cache import path_sha256

        try:
            summary = json.loads(stdout)
        except ValueError:
            return
        with self.lock:
            key, declared, declared_outputs = self._key(command, argv, cwd)
            reads = {}
            for p in dict.fromkeys([*declared, *summary.get("inputs", [])]):
                digest = path_sha256(os.path.join(cwd, p), self.cache.memo)
                if digest is None:
                    return
                reads[_norm_path(p, cwd)] = digest
            outputs = _outputs_to_store(summary.get("outputs", []), declared_outputs, cwd)
            summary.pop("cache", None)
            self.cache.store(key, reads, outputs, summary, cwd=cwd)

    def save_memo(self) -> None:
        """Keep the hashes this run computed for the next (:meth:`bakekit.io.cache.BakeCache.save_memo`)."""
        with self.lock:
            self.cache.save_memo()
