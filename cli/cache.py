"""``--cache DIR`` on every command: restore a bake whose inputs have not changed instead of baking it.

The key and the store are :mod:`bakekit.io.cache`'s; this module turns a click invocation into the key's
normalised words (every file the command reads by its role in the command's recipe declaration, replaced
by the hash of its bytes) and restores or stores the outputs around the command's own function.
"""
from __future__ import annotations

import os
from pathlib import Path

import click

# parameters that change what is printed, never the bytes written
NOT_IN_KEY = ("as_json", "quiet", "verbose", "depfile", "cache", "max_pixels")


def _roles(command_name: str) -> dict[str, str]:
    from .run import command_spec

    spec = command_spec(command_name)
    return {} if spec is None else {name: p.role for name, p in spec.params.items()}


def _norm_path(value: str) -> str:
    return os.path.normpath(os.path.relpath(os.path.abspath(value)))


def key_words(params: dict, roles: dict[str, str]) -> tuple[list[str], list[str], list[str]]:
    """``(words, inputs, outputs)``: the normalised words of one invocation (see :mod:`bakekit.io.cache`),
    and the input and output paths it names."""
    from bakekit.io.cache import path_sha256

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
                digest = path_sha256(v) if os.path.exists(str(v)) else None
                if digest is None:
                    shown.append(f"name:{v}")  # a built-in name (teapot) or a file that is not there
                else:
                    shown.append(f"sha256:{digest}")
                    inputs.append(str(v))
            words.append(f"{name}={shown!r}")
        elif role == "output":
            shown = [None if v is None else _norm_path(str(v)) for v in values]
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


def run_cached(cache_dir: str, report, call):
    """Run ``call()`` (the command's own function) through the cache in ``cache_dir``.

    A hit restores the outputs atomically, writes the depfile and prints the summary the bake printed
    (its ``cache`` field ``hit``); a miss runs the bake and, when it succeeds, stores what it wrote and
    read (``cache``: ``miss``)."""
    from bakekit import __version__
    from bakekit.io.cache import BakeCache, command_key, path_sha256
    from bakekit.summary import BakeSummary

    ctx = click.get_current_context()
    cache = BakeCache(cache_dir)
    words, declared, _ = key_words(ctx.params, _roles(ctx.command.name))
    key = command_key(__version__, ctx.command.name, words)
    hit = cache.lookup(key)
    if hit is not None:
        restore_outputs(cache, hit)
        fields = {k: v for k, v in hit.summary.items() if k in BakeSummary.__dataclass_fields__}
        # the summary in this invocation's spelling of its paths
        spelling = {_norm_path(str(v)): str(v) for v in _path_values(ctx.params)}
        fields["inputs"] = [spelling.get(p, p) for p in fields.get("inputs", [])]
        fields["outputs"] = [{**o, "path": spelling.get(o["path"], o["path"])} for o in fields.get("outputs", [])]
        summary = BakeSummary(**fields)
        summary.cache = "hit"
        report.finish(summary)
        return None
    before = {p: path_sha256(p) for p in declared}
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
            digest = path_sha256(p)
            if digest is None or (p in before and before[p] != digest):
                return result  # an input changed (or vanished) during the bake: do not store
            reads[_norm_path(p)] = digest
        # paths relative to the current folder, so a hit in another checkout restores into that checkout
        outputs = [(_norm_path(o["path"]), "folder" if os.path.isdir(o["path"]) else "file")
                   for o in summary.outputs if os.path.exists(o["path"])]
        data = summary.to_dict()
        data.pop("cache", None)
        data["inputs"] = [_norm_path(p) for p in data["inputs"]]
        data["outputs"] = [{**o, "path": _norm_path(o["path"])} for o in data["outputs"]]
        cache.store(key, reads, outputs, data)
    return result


def restore_outputs(cache, hit) -> None:
    """Write a hit's outputs: each file atomically, each folder as a whole (built aside, then swapped)."""
    from bakekit.io.paths import write_bytes_atomic

    for out in hit.outputs:
        if out.kind == "file":
            write_bytes_atomic(out.path, cache.blob_bytes(out.files[""]))
            continue
        target = Path(out.path)
        staging = target.with_name(f".{target.name}.bkc-{os.getpid()}")
        try:
            for rel, digest in out.files.items():
                f = staging / rel
                f.parent.mkdir(parents=True, exist_ok=True)
                f.write_bytes(cache.blob_bytes(digest))
            _swap_folder(staging, target)
        finally:
            if staging.exists():
                import shutil

                shutil.rmtree(staging, ignore_errors=True)


def _swap_folder(staging: Path, target: Path) -> None:
    import shutil

    if not target.exists():
        os.rename(staging, target)
        return
    aside = target.with_name(f".{target.name}.old-{os.getpid()}")
    os.rename(target, aside)
    try:
        os.rename(staging, target)
    except OSError:
        os.rename(aside, target)
        raise
    shutil.rmtree(aside, ignore_errors=True)
