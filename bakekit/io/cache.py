"""A content-addressed bake cache: a bake whose inputs have not changed is restored, not baked again.

A bake is keyed in two steps, the way ccache's direct mode keys a compilation:

1. The **command key** hashes bakekit's version, the command name and its normalised argument words:
   every word naming a file the command reads is replaced by the SHA-256 of that file's bytes (a folder
   by the hash of its sorted listing of names and file hashes), output paths are kept as written
   (relative to the current folder: their extension chooses the format), and words that change only what
   is printed (``--json``, ``-q``, ``-v``, ``--depfile``, ``--cache``) are left out.
2. A bake may read more files than its arguments name (a glTF's buffers, a scene file's textures): the
   **read list** is the summary's ``inputs`` (what ``--depfile`` names). Under each command key the cache
   keeps a *manifest* of the read lists seen with the entry each led to; a lookup re-hashes the listed
   files and takes the entry whose every hash matches. The entry key hashes the command key and that
   read list with its hashes.

A recipe (``bakekit run --cache``) also leaves a **plan** under the *run key*, the hash of bakekit's
version and the recipe's bytes: its entries as run planned them (argument words, declared files, order)
and, per entry, the command keys seen with the hashes of the files the key hashed (its *probes*). A
re-run reads the plan instead of parsing the recipe with the commands' own options, re-hashes the probes
and, where they match, has the command key without importing any bake: an all-hits re-run costs the
hashing of its inputs and the copying of its outputs (see :mod:`bakekit_cli.rerun`). The plan only
finds a command key; the entry it leads to is checked exactly as above.

On disk (every file written atomically: a temporary beside it, then ``os.replace``)::

    DIR/v1/blobs/<sha256>                 output bytes, by their own hash (shared between entries)
    DIR/v1/manifests/<command key>.json   [{"reads": {path: sha256}, "entry": <entry key>}, ...]
    DIR/v1/entries/<entry key>.json       {"outputs": [{"path", "kind", "files": {rel: sha256}}],
                                           "summary": {...}, "sha256": <hash of the rest>}
    DIR/v1/runs/<run key>.json            {"plan": {"entries": [...]}, "sha256": <hash of the plan>}

SHA-256 because it is the fastest of hashlib's hashes on a CPU with SHA extensions (OpenSSL uses
them): 1.35 GB/s here against 0.69 GB/s for BLAKE2b, measured on the cluster bench's 16 MB of inputs.

A corrupt or truncated entry (its stored hash does not match, a blob's bytes do not hash to its name, a
file missing) is a miss: it is deleted and the bake runs again, never used. Concurrent writers are safe:
blobs are content-addressed and every file is replaced whole.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from ..errors import OptionError

FORMAT = "v1"
_SUBFOLDERS = ("blobs", "manifests", "entries", "runs")
_UNKNOWN = object()


class CacheError(OptionError):
    """The cache folder cannot be used (not a folder, not writable): a usage error naming ``cache``."""

    def __init__(self, message: str):
        super().__init__(message, "cache")


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, hex (``hashlib.file_digest``: read into one reused buffer, 25 % faster
    here than reading 1 MB blocks)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def path_sha256(path: str | os.PathLike) -> str | None:
    """The hash of a file's bytes, or of a folder's sorted ``name: hash`` listing (recursively);
    ``None`` when the path does not exist (a bake that reads it will fail, so nothing is cached)."""
    p = Path(path)
    if p.is_file():
        return file_sha256(p)
    if p.is_dir():
        h = hashlib.sha256(b"folder\n")
        for child in sorted(p.rglob("*")):
            if child.is_file():
                h.update(f"{child.relative_to(p).as_posix()}\0{file_sha256(child)}\n".encode())
        return h.hexdigest()
    return None


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


# What a bake writes for the same inputs, beyond the version string: bump it with every change to output
# bytes (an encoder, a sampling rule, a rounding), so no cache, shared or old, restores what this bakekit
# would no longer write. 2: bakekit's own BC5/BC6H encoders, seamless bicubic cube edges, the Morton BVH.
# 3: an OBJ's vertices of one position in a stable order (meshes written from an OBJ with seams).
OUTPUT_REVISION = 3


def command_key(version: str, command: str, words: list[str]) -> str:
    """The first-level key: bakekit's version and :data:`OUTPUT_REVISION`, the command and its normalised
    words (see the module)."""
    return _digest({"bakekit": version, "outputs": OUTPUT_REVISION, "command": command, "words": list(words)})


def _holds(path: Path, digest: str) -> bool:
    """``path`` is a plain file (not a link) with the bytes hashing to ``digest`` and a published file's mode."""
    import stat

    try:
        st = os.lstat(path)
    except OSError:
        return False
    if not stat.S_ISREG(st.st_mode) or stat.S_IMODE(st.st_mode) != 0o644 & ~_umask():
        return False
    try:
        return file_sha256(path) == digest
    except OSError:
        return False


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class KnownHashes(dict):
    """``path -> hash`` of the files read so far in one run (for :func:`hashed`), keeping only the paths
    in ``keep``: a file the run itself writes is hashed again after it is written."""

    def __init__(self, keep):
        super().__init__()
        self.keep = frozenset(keep)

    def __setitem__(self, path, digest):
        if path in self.keep:
            super().__setitem__(path, digest)


def run_key(version: str, recipe_bytes: bytes) -> str:
    """The key of a recipe's plan: bakekit's version and :data:`OUTPUT_REVISION`, and the recipe's bytes."""
    return _digest({"bakekit": version, "outputs": OUTPUT_REVISION,
                    "recipe": hashlib.sha256(recipe_bytes).hexdigest()})


def hashed(path: str, known: dict | None) -> str | None:
    """:func:`path_sha256` of ``path``, remembered in ``known`` (a dict of path -> hash, or ``None``): each
    file is read once per run, however many entries name it. ``known`` may decline to keep a path (a
    file the run itself writes)."""
    if known is None:
        return path_sha256(path)
    digest = known.get(path, _UNKNOWN)
    if digest is _UNKNOWN:
        digest = path_sha256(path)
        known[path] = digest
    return digest


class CachedOutput:
    """One output of a cached bake: ``path`` as the command wrote it, a ``file`` or a ``folder`` of files
    (``files`` maps each file's path relative to the output, ``""`` for a plain file, to its blob hash).
    (Plain classes, not dataclasses: an all-hits re-run imports this module, and ``dataclasses`` costs
    more to import than the re-run's whole restore.)"""

    __slots__ = ("path", "kind", "files")

    def __init__(self, path: str, kind: str, files: dict[str, str] | None = None):
        self.path, self.kind, self.files = path, kind, dict(files or {})


class CacheHit:
    """A verified entry: its key, its outputs, the summary its bake printed, the files it read and their hashes."""

    __slots__ = ("entry_key", "outputs", "summary", "reads")

    def __init__(self, entry_key: str, outputs: list[CachedOutput], summary: dict, reads: dict[str, str]):
        self.entry_key, self.outputs, self.summary, self.reads = entry_key, outputs, summary, reads


class BakeCache:
    """The cache in folder ``root`` (created on first use)."""

    def __init__(self, root: str | os.PathLike, create: bool = True):
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise CacheError(f"{self.root}: the cache is not a folder")
        self.base = self.root / FORMAT
        if not create:
            if not all((self.base / sub).is_dir() for sub in _SUBFOLDERS):
                raise CacheError(f"{self.root}: not a bake cache (yet)")
            return
        try:
            for sub in _SUBFOLDERS:
                (self.base / sub).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CacheError(f"{self.root}: cannot use as a cache: {exc.strerror or exc}") from None

    # ------------------------------------------------------------------------------------------------
    def _write(self, target: Path, data: bytes) -> None:
        import tempfile

        fd, tmp = tempfile.mkstemp(prefix=".bkc.", dir=target.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, target)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise

    def _blob(self, digest: str) -> Path:
        return self.base / "blobs" / digest

    def _put_blob(self, path: Path) -> str:
        digest = file_sha256(path)
        target = self._blob(digest)
        if not target.is_file() or file_sha256(target) != digest:
            self._write(target, path.read_bytes())
        return digest

    def _read_json(self, path: Path):
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            return None

    # ------------------------------------------------------------------------------------------------
    def lookup(self, key: str, cwd: str | os.PathLike = ".", known: dict | None = None) -> CacheHit | None:
        """The entry stored under command ``key`` whose read list still hashes the same, its blobs
        verified; ``None`` on a miss (a corrupt entry found on the way is deleted). ``known`` remembers
        the hashes of files already read, by ``os.path.normpath(os.path.join(cwd, path))`` (see
        :func:`hashed`)."""
        manifest = self._read_json(self.base / "manifests" / f"{key}.json")
        if not isinstance(manifest, list):
            return None
        current = {} if known is None else known
        for candidate in manifest:
            if not isinstance(candidate, dict) or not isinstance(candidate.get("reads"), dict):
                continue
            reads = candidate["reads"]
            ok = True
            for path, digest in reads.items():
                if hashed(os.path.normpath(os.path.join(cwd, path)), current) != digest:
                    ok = False
                    break
            if not ok:
                continue
            hit = self._load_entry(str(candidate.get("entry", "")), reads)
            if hit is not None:
                return hit
        return None

    def _load_entry(self, entry_key: str, reads: dict) -> CacheHit | None:
        path = self.base / "entries" / f"{entry_key}.json"
        if not entry_key or os.sep in entry_key:
            return None
        data = self._read_json(path)
        try:
            body = {k: data[k] for k in ("outputs", "summary")}
            if data["sha256"] != _digest(body):
                raise ValueError("entry hash")
            outputs = [CachedOutput(o["path"], o["kind"], dict(o["files"])) for o in body["outputs"]]
            for out in outputs:
                for digest in out.files.values():
                    blob = self._blob(digest)
                    if not blob.is_file() or file_sha256(blob) != digest:
                        raise ValueError("blob hash")
        except (TypeError, KeyError, ValueError, OSError):
            self._discard(path)
            return None
        return CacheHit(entry_key, outputs, body["summary"], dict(reads))

    def _discard(self, path: Path) -> None:
        try:
            path.unlink()
        except OSError:
            pass

    def store(self, key: str, reads: dict[str, str], outputs: list[tuple[str, str]], summary: dict,
              cwd: str | os.PathLike = ".") -> str:
        """Store a finished bake under command ``key``: ``reads`` maps every file it read to its hash
        (taken before the bake), ``outputs`` lists ``(path, kind)`` of what it wrote (``kind`` ``file``
        or ``folder``). Returns the entry key."""
        entry_outputs = []
        for path, kind in outputs:
            full = Path(cwd, path)
            if kind == "folder":
                files = {f.relative_to(full).as_posix(): self._put_blob(f)
                         for f in sorted(full.rglob("*")) if f.is_file()}
            else:
                files = {"": self._put_blob(full)}
            entry_outputs.append({"path": path, "kind": kind, "files": files})
        body = {"outputs": entry_outputs, "summary": summary}
        entry_key = _digest({"command": key, "reads": sorted(reads.items())})
        self._write(self.base / "entries" / f"{entry_key}.json",
                    json.dumps({**body, "sha256": _digest(body)}, sort_keys=True).encode())
        manifest_path = self.base / "manifests" / f"{key}.json"
        manifest = self._read_json(manifest_path)
        manifest = [c for c in manifest if isinstance(c, dict) and c.get("entry") != entry_key] \
            if isinstance(manifest, list) else []
        manifest.append({"reads": dict(sorted(reads.items())), "entry": entry_key})
        self._write(manifest_path, json.dumps(manifest[-16:], sort_keys=True).encode())
        return entry_key

    def blob_bytes(self, digest: str) -> bytes:
        return self._blob(digest).read_bytes()

    def restore(self, hits: list[tuple[CacheHit, str | os.PathLike | None]]) -> None:
        """Write the outputs of ``hits`` (each ``(hit, cwd)``: its paths are relative to ``cwd``) as one set
        through the publish step (:mod:`bakekit.io.publish`): files atomically, each folder staged and
        swapped in whole, all published together when this returns (not with the set of the command
        restoring them: ``bakekit run``).

        A file output that already holds the cached bytes (its hash), as a plain file with the mode a
        publish gives, is left as it is and only has its modification time set to now, as a write would:
        replacing a file by rename makes ext4 flush the new one first (~2 ms a file here), which was half
        of an unchanged recipe's re-run."""
        from .paths import write_bytes_atomic
        from .publish import OutputSet

        with OutputSet() as outputs:
            for hit, cwd in hits:
                for out in hit.outputs:
                    target = Path(cwd or ".", out.path)
                    if out.kind == "file" and _holds(target, out.files.get("", "")):
                        os.utime(target)
                        continue
                    if out.kind == "folder":
                        outputs.folder(target)
                    for rel, digest in out.files.items():
                        write_bytes_atomic(target / rel if rel else target, self.blob_bytes(digest))

    # -- plans of recipes -----------------------------------------------------------------------------
    def load_plan(self, key: str) -> dict | None:
        """The plan stored under run ``key`` (see the module), or ``None``; a corrupt one is deleted."""
        path = self.base / "runs" / f"{key}.json"
        data = self._read_json(path)
        if data is None:
            return None
        if not isinstance(data, dict) or not isinstance(data.get("plan"), dict) \
                or data.get("sha256") != _digest(data["plan"]):
            self._discard(path)
            return None
        return data["plan"]

    def store_plan(self, key: str, plan: dict) -> None:
        self._write(self.base / "runs" / f"{key}.json",
                    json.dumps({"plan": plan, "sha256": _digest(plan)}, sort_keys=True).encode())
