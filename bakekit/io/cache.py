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

On disk (every file written atomically: a temporary beside it, then ``os.replace``)::

    DIR/v1/blobs/<sha256>                 output bytes, by their own hash (shared between entries)
    DIR/v1/manifests/<command key>.json   [{"reads": {path: sha256}, "entry": <entry key>}, ...]
    DIR/v1/entries/<entry key>.json       {"outputs": [{"path", "kind", "files": {rel: sha256}}],
                                           "summary": {...}, "sha256": <hash of the rest>}

A corrupt or truncated entry (its stored hash does not match, a blob's bytes do not hash to its name, a
file missing) is a miss: it is deleted and the bake runs again, never used. Concurrent writers are safe:
blobs are content-addressed and every file is replaced whole.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BakeError

FORMAT = "v1"
_CHUNK = 1 << 20


class CacheError(BakeError):
    """The cache folder cannot be used (not a folder, not writable)."""


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while True:
            block = fh.read(_CHUNK)
            if not block:
                break
            h.update(block)
    return h.hexdigest()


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


def command_key(version: str, command: str, words: list[str]) -> str:
    """The first-level key: bakekit's version, the command and its normalised words (see the module)."""
    return _digest({"bakekit": version, "command": command, "words": list(words)})


@dataclass
class CachedOutput:
    """One output of a cached bake: ``path`` as the command wrote it, a ``file`` or a ``folder`` of files
    (``files`` maps each file's path relative to the output, ``""`` for a plain file, to its blob hash)."""

    path: str
    kind: str
    files: dict[str, str] = field(default_factory=dict)


@dataclass
class CacheHit:
    entry_key: str
    outputs: list[CachedOutput]
    summary: dict
    reads: dict[str, str]


class BakeCache:
    """The cache in folder ``root`` (created on first use)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise CacheError(f"{self.root}: the cache is not a folder")
        self.base = self.root / FORMAT
        try:
            for sub in ("blobs", "manifests", "entries"):
                (self.base / sub).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CacheError(f"{self.root}: cannot use as a cache: {exc.strerror or exc}") from None

    # ------------------------------------------------------------------------------------------------
    def _write(self, target: Path, data: bytes) -> None:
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
    def lookup(self, key: str, cwd: str | os.PathLike = ".") -> CacheHit | None:
        """The entry stored under command ``key`` whose read list still hashes the same, its blobs
        verified; ``None`` on a miss (a corrupt entry found on the way is deleted)."""
        manifest = self._read_json(self.base / "manifests" / f"{key}.json")
        if not isinstance(manifest, list):
            return None
        current: dict[str, str | None] = {}
        for candidate in manifest:
            if not isinstance(candidate, dict) or not isinstance(candidate.get("reads"), dict):
                continue
            reads = candidate["reads"]
            ok = True
            for path, digest in reads.items():
                if path not in current:
                    current[path] = path_sha256(os.path.join(cwd, path))
                if current[path] != digest:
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
