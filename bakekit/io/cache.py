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
and, where they match, has the command key without importing any bake (see :mod:`bakekit_cli.rerun`).
The plan only finds a command key; the entry it leads to is checked exactly as above.

Hashing a file that has not changed since the last run is what a **digest memo** saves
(:class:`DigestMemo`): a file's hash is remembered with its identity (device, inode, size, mtime, ctime)
and used again only while the identity is the same and the file had not changed for a safe margin
before it was hashed (git's "racy clean" rule). Inputs and the outputs already in place are checked
through it, so an unchanged all-hits re-run opens none of them; blobs and entries, the cache's own
files, are always hashed when they are used, and a blob not needed (its output already holds its bytes)
is not read at all.

On disk (every file written atomically: a temporary beside it, then ``os.replace``)::

    DIR/v1/blobs/<sha256>                 output bytes, by their own hash (shared between entries)
    DIR/v1/manifests/<command key>.json   [{"reads": {path: sha256}, "entry": <entry key>}, ...]
    DIR/v1/entries/<entry key>.json       {"outputs": [{"path", "kind", "files": {rel: sha256}}],
                                           "summary": {...}, "sha256": <hash of the rest>}
    DIR/v1/runs/<run key>.json            {"plan": {"entries": [...]}, "sha256": <hash of the plan>}
    DIR/v1/digests/<boot id>/<hash of a folder>.json
                                          {"format", "folder", "files": {name: [dev, ino, size, mtime_ns,
                                           ctime_ns, hashed_at_ns, sha256]}, "sha256": <hash of the rest>}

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
import time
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


def path_sha256(path: str | os.PathLike, memo: DigestMemo | None = None) -> str | None:
    """The hash of a file's bytes, or of a folder's sorted ``name: hash`` listing (recursively);
    ``None`` when the path does not exist (a bake that reads it will fail, so nothing is cached).
    With ``memo`` (:class:`DigestMemo`), an unchanged file's hash comes from the memo."""
    digest_of = file_sha256 if memo is None else memo.sha256
    p = Path(path)
    if p.is_file():
        return digest_of(p)
    if p.is_dir():
        h = hashlib.sha256(b"folder\n")
        for child in sorted(p.rglob("*")):
            if child.is_file():
                h.update(f"{child.relative_to(p).as_posix()}\0{digest_of(child)}\n".encode())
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


def _holds(path: Path, digest: str, memo: DigestMemo | None = None) -> list[int] | None:
    """The identity (:func:`_identity`) of ``path`` if it is a plain file (not a link) with the bytes hashing
    to ``digest`` (by ``memo`` when given) and a published file's mode, else ``None``."""
    import stat

    try:
        st = os.lstat(path)
    except OSError:
        return None
    if not stat.S_ISREG(st.st_mode) or stat.S_IMODE(st.st_mode) != 0o644 & ~_umask():
        return None
    try:
        held = file_sha256(path) if memo is None else memo.sha256(path)
    except OSError:
        return None
    return _identity(st) if held == digest else None


def _still(path: Path, identity: list[int]) -> bool:
    """``path`` is the same file, unchanged since its identity was taken."""
    try:
        return _identity(os.lstat(path)) == identity
    except OSError:
        return False


def _newest_mtime_ns(paths, more=()) -> int:
    """The newest modification time of ``paths`` and ``more`` (those not there do not count)."""
    newest = 0
    for p in [*paths, *more]:
        try:
            newest = max(newest, os.stat(p).st_mtime_ns)
        except OSError:
            pass
    return newest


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


def hashed(path: str, known: dict | None, memo: DigestMemo | None = None) -> str | None:
    """:func:`path_sha256` of ``path`` (through ``memo``, if given), remembered in ``known`` (a dict of
    path -> hash, or ``None``): each file is hashed once per run, however many entries name it. ``known``
    may decline to keep a path (a file the run itself writes)."""
    if known is None:
        return path_sha256(path, memo)
    digest = known.get(path, _UNKNOWN)
    if digest is _UNKNOWN:
        digest = path_sha256(path, memo)
        known[path] = digest
    return digest


# ---------------------------------------------------------------------------------------------------
# The digest memo: a file's hash remembered by the file's identity, so an unchanged file is not read again
# ---------------------------------------------------------------------------------------------------
MEMO_MARGIN_NS = 2_000_000_000  # a file changed less than this before it was hashed is not trusted (see DigestMemo)
MEMO_FORMAT = 1
MEMO_PER_FOLDER = 4096  # entries kept per folder (the newest hashed): a memo file stays quick to read
MEMO_KEEP_DAYS = 30  # a memo scope (a boot, a machine) not written for this long is removed


def _now() -> int:
    """This machine's clock, ns (a test moves it to stand for a hash taken long after the file changed)."""
    return time.time_ns()


def _identity(st: os.stat_result) -> list[int]:
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def _memo_scope() -> str:
    """The name of this machine's memo: the kernel's boot id on Linux (``st_dev``/``st_ino`` name one file
    only within one running kernel), else the host name. A cache folder shared between machines keeps one
    memo per machine, so no machine trusts another's file identities."""
    try:
        with open("/proc/sys/kernel/random/boot_id", "rb") as fh:
            scope = fh.read().strip().decode("ascii")
    except (OSError, UnicodeDecodeError):
        scope = os.uname().nodename if hasattr(os, "uname") else "host"
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in scope) or "host"


class DigestMemo:
    """SHA-256s of files remembered between runs by the file's identity, so an unchanged input, or an output
    that already holds a cache entry's bytes, is checked with one ``stat`` instead of being read again.

    Each file's entry is ``[st_dev, st_ino, st_size, st_mtime_ns, st_ctime_ns, hashed_at_ns, sha256]``: the
    identity comes from ``fstat`` of the descriptor the bytes were read from, *after* reading them, and
    ``hashed_at_ns`` from this machine's clock (``time.time_ns``) *before* the file was opened. An entry
    stands for the file's bytes only while both hold:

    1. ``os.stat(path)`` shows the same five numbers. A write sets ``ctime`` to the time of the write and no
       call sets it back (``utime`` sets ``mtime`` and *raises* ``ctime``), a replaced file has another
       inode or a newer ``ctime``, a truncated one another size.
    2. ``max(mtime, ctime) < hashed_at - MEMO_MARGIN_NS`` (git's "racy clean" rule, ccache's "too new"
       check). A file system stamps times from a coarse clock (a kernel tick behind the real time; whole
       seconds on FAT, ext3, HFS+: FAT's mtime has 2 s steps), so a write just after the hash could leave
       ``ctime`` exactly as it was. A file last changed at least the margin before the hash began was not
       written during the read (that write would show in the ``fstat``), and any later write stamps a time
       no earlier than ``hashed_at - MEMO_MARGIN_NS``, so it changes ``ctime``. A file too new to trust is
       hashed again next time, with a new ``hashed_at``, and trusted from then on (it is not even
       remembered: an entry that fails this rule when it is made would fail it for ever).

    The rule assumes the file system's clock is not behind this machine's by more than the margin (a network
    file system's server with a wrong clock: its files then only look newer, which costs hashing, when it is
    ahead). What the memo cannot see is a change that keeps every number (bytes rotting on the disk, a tool
    that rewrites a file and forges its ``ctime``): the same trade git, make and ccache's inode cache make.
    The cache's own files (blobs, entries) are never taken from the memo: a blob is hashed whenever it is used.

    On disk: ``DIR/v1/digests/<scope>/<hash of the folder>.json`` per folder of hashed files,
    ``{"format", "folder", "files": {name: entry}, "sha256"}`` (scope: :func:`_memo_scope`). A damaged or
    foreign memo file is ignored (its files are hashed again); writers replace files whole and merge, so
    concurrent runs only lose each other's newest entries. Thread-safe."""

    def __init__(self, root: Path | None):
        import threading

        self.folder = None if root is None else root / "digests" / _memo_scope()
        self.folders: dict[str, dict] = {}  # folder (absolute, normalised) -> {name: entry}, as read
        self.fresh: dict[str, dict] = {}  # entries hashed by this process, to save
        self.now = _now  # the clock
        self.lock = threading.Lock()

    def _file(self, folder: str) -> Path:
        return self.folder / f"{hashlib.sha256(folder.encode('utf-8', 'surrogateescape')).hexdigest()[:32]}.json"

    def _on_disk(self, folder: str) -> dict:
        """The entries of ``folder``'s memo file: {} when it is missing, damaged (its stored hash) or foreign,
        and without any entry of the wrong shape."""
        data = _read_json_file(self._file(folder))
        if not (isinstance(data, dict) and data.get("format") == MEMO_FORMAT and data.get("folder") == folder
                and isinstance(data.get("files"), dict)
                and data.get("sha256") == _digest({"folder": folder, "files": data["files"]})):
            return {}
        return {name: entry for name, entry in data["files"].items() if _well_formed(entry)}

    def _entries(self, folder: str) -> dict:
        entries = self.folders.get(folder)
        if entries is None:
            entries = {} if self.folder is None else self._on_disk(folder)
            self.folders[folder] = entries
        return entries

    def sha256(self, path: str | os.PathLike) -> str:
        """The SHA-256 of the file at ``path`` (hex): from the memo when its entry stands (see the class),
        else read and hashed (:func:`file_sha256`), and the new entry remembered. Raises ``OSError`` as
        ``open`` does."""
        full = os.path.abspath(path)
        folder, name = os.path.split(full)
        st = os.stat(full)
        with self.lock:
            entry = self._entries(folder).get(name)
        if entry is not None and entry[:5] == _identity(st) \
                and max(st.st_mtime_ns, st.st_ctime_ns) < entry[5] - MEMO_MARGIN_NS:
            return entry[6]
        hashed_at = self.now()
        with open(full, "rb") as fh:
            digest = hashlib.file_digest(fh, "sha256").hexdigest()
            st = os.fstat(fh.fileno())
        if max(st.st_mtime_ns, st.st_ctime_ns) < hashed_at - MEMO_MARGIN_NS:  # else it could never be trusted
            with self.lock:
                fresh = [*_identity(st), hashed_at, digest]
                self._entries(folder)[name] = fresh
                self.fresh.setdefault(folder, {})[name] = fresh
        return digest

    def _forget_old_scopes(self) -> None:
        """Remove the memos of earlier boots (or other machines) that no run has written for
        :data:`MEMO_KEEP_DAYS` days: a machine that comes back only hashes its files again."""
        import shutil

        old = time.time() - MEMO_KEEP_DAYS * 86400
        try:
            scopes = list(os.scandir(self.folder.parent))
        except OSError:
            return
        for scope in scopes:
            try:
                if scope.is_dir(follow_symlinks=False) and scope.stat(follow_symlinks=False).st_mtime < old:
                    shutil.rmtree(scope.path, ignore_errors=True)
            except OSError:
                pass

    def save(self) -> None:
        """Write the entries hashed since the last save, each folder's file merged with what is on disk now.
        A memo that cannot be written is no loss (the next run hashes again)."""
        if self.folder is None:
            return
        with self.lock:
            fresh, self.fresh = self.fresh, {}
        if fresh and not self.folder.is_dir():  # this machine's first memo since it booted
            self._forget_old_scopes()
        for folder, names in fresh.items():
            target = self._file(folder)
            files = self._on_disk(folder)  # a damaged file is dropped, never merged and signed again
            files.update(names)
            if len(files) > MEMO_PER_FOLDER:
                files = dict(sorted(files.items(), key=lambda kv: kv[1][5])[-MEMO_PER_FOLDER:])
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                _write_atomic(target, json.dumps({"format": MEMO_FORMAT, "folder": folder, "files": files,
                                                  "sha256": _digest({"folder": folder, "files": files})}).encode())
            except OSError:
                pass


def _well_formed(entry) -> bool:
    """A memo entry as :meth:`DigestMemo.sha256` writes it: five identity integers, the time it was hashed
    (integer nanoseconds) and a SHA-256 in hex."""
    return (isinstance(entry, list) and len(entry) == 7
            and all(isinstance(x, int) and not isinstance(x, bool) for x in entry[:6])
            and isinstance(entry[6], str) and len(entry[6]) == 64
            and all(c in "0123456789abcdef" for c in entry[6]))


class CachedOutput:
    """One output of a cached bake: ``path`` as the command wrote it, a ``file`` or a ``folder`` of files
    (``files`` maps each file's path relative to the output, ``""`` for a plain file, to its blob hash).
    (Plain classes, not dataclasses: an all-hits re-run imports this module, and ``dataclasses`` costs
    more to import than the re-run's whole restore.)"""

    __slots__ = ("path", "kind", "files", "in_place", "verified")

    def __init__(self, path: str, kind: str, files: dict[str, str] | None = None):
        self.path, self.kind, self.files = path, kind, dict(files or {})
        self.in_place: list[int] | None = None  # the identity of the file found holding the bytes at lookup
        self.verified: set[str] = set()  # blobs whose bytes were hashed at lookup


class CacheHit:
    """A verified entry: its key, its outputs, the summary its bake printed, the files it read and their hashes."""

    __slots__ = ("entry_key", "outputs", "summary", "reads")

    def __init__(self, entry_key: str, outputs: list[CachedOutput], summary: dict, reads: dict[str, str]):
        self.entry_key, self.outputs, self.summary, self.reads = entry_key, outputs, summary, reads


def _write_atomic(target: Path, data: bytes) -> None:
    """Replace ``target`` by ``data`` whole: a temporary beside it (created exclusively, mode 0600, as
    ``tempfile.mkstemp`` makes one; named here, which spares a re-run importing ``tempfile``), then
    ``os.replace``."""
    for attempt in range(100):
        tmp = os.path.join(target.parent, f".bkc.{os.getpid()}.{time.monotonic_ns()}.{attempt}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600)
            break
        except FileExistsError:
            continue
    else:
        raise FileExistsError(f"{target.parent}: no free temporary name")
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


def _read_json_file(path: Path):
    try:
        with open(path, "rb") as fh:
            return json.loads(fh.read())
    except (OSError, ValueError, UnicodeDecodeError):
        return None


class CacheDamaged(ValueError):
    """A cache file whose bytes do not hash as stored."""


class BakeCache:
    """The cache in folder ``root`` (created on first use). ``memo`` is its :class:`DigestMemo`: the hashes of
    the files a lookup reads (inputs, outputs already in place) come from it; call :meth:`save_memo` when done."""

    def __init__(self, root: str | os.PathLike, create: bool = True):
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise CacheError(f"{self.root}: the cache is not a folder")
        self.base = self.root / FORMAT
        self.memo = DigestMemo(self.base)
        if not create:
            if not all((self.base / sub).is_dir() for sub in _SUBFOLDERS):
                raise CacheError(f"{self.root}: not a bake cache (yet)")
            return
        try:
            for sub in _SUBFOLDERS:
                (self.base / sub).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CacheError(f"{self.root}: cannot use as a cache: {exc.strerror or exc}") from None

    def save_memo(self) -> None:
        """Keep the hashes this process computed for the next run (:meth:`DigestMemo.save`)."""
        self.memo.save()

    # ------------------------------------------------------------------------------------------------
    def _write(self, target: Path, data: bytes) -> None:
        _write_atomic(target, data)

    def _blob(self, digest: str) -> Path:
        return self.base / "blobs" / digest

    def _put_blob(self, path: Path) -> str:
        digest = self.memo.sha256(path)  # remembered: the output is in place on the next run
        target = self._blob(digest)
        if not target.is_file() or file_sha256(target) != digest:
            self._write(target, path.read_bytes())
        return digest

    def _read_json(self, path: Path):
        return _read_json_file(path)

    # ------------------------------------------------------------------------------------------------
    def lookup(self, key: str, cwd: str | os.PathLike = ".", known: dict | None = None) -> CacheHit | None:
        """The entry stored under command ``key`` whose read list still hashes the same (through the memo),
        checked; ``None`` on a miss (a corrupt entry found on the way is deleted). ``known`` remembers
        the hashes of files already read, by ``os.path.normpath(os.path.join(cwd, path))`` (see
        :func:`hashed`).

        The check: the entry's stored hash, and for each output file either the file at its path already
        holds the bytes (a plain file with a published file's mode: :attr:`CachedOutput.in_place`), or the
        blob to restore it from hashes to its name (:attr:`CachedOutput.verified`). A blob that is not needed
        is not read; one that is needed is always hashed, never taken from the memo."""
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
                if hashed(os.path.normpath(os.path.join(cwd, path)), current, self.memo) != digest:
                    ok = False
                    break
            if not ok:
                continue
            hit = self._load_entry(str(candidate.get("entry", "")), reads, cwd)
            if hit is not None:
                return hit
        return None

    def _load_entry(self, entry_key: str, reads: dict, cwd: str | os.PathLike = ".") -> CacheHit | None:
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
                if out.kind == "file" and set(out.files) == {""}:
                    out.in_place = _holds(Path(cwd, out.path), out.files[""], self.memo)
                    if out.in_place is not None:
                        continue
                for digest in out.files.values():
                    blob = self._blob(digest)
                    if not blob.is_file() or file_sha256(blob) != digest:
                        raise ValueError("blob hash")
                    out.verified.add(digest)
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

    def blob_bytes(self, digest: str, verify: bool = False) -> bytes:
        """The bytes of blob ``digest``; with ``verify``, checked against the name. :class:`CacheDamaged` if they
        do not match, or the blob cannot be read."""
        try:
            data = self._blob(digest).read_bytes()
        except OSError:  # pruned or removed since the lookup (which may not have read it): a miss
            raise CacheDamaged(f"blob {digest} is gone") from None
        if verify and hashlib.sha256(data).hexdigest() != digest:
            self._discard(self._blob(digest))
            raise CacheDamaged(f"blob {digest}")
        return data

    def restore(self, hits: list[tuple[CacheHit, str | os.PathLike | None]], newer_than=()) -> None:
        """Write the outputs of ``hits`` (each ``(hit, cwd)``: its paths are relative to ``cwd``) as one set
        through the publish step (:mod:`bakekit.io.publish`): files atomically, each folder staged and
        swapped in whole, all published together when this returns (not with the set of the command
        restoring them: ``bakekit run``). Bytes from a blob the lookup did not hash are hashed before they
        are written (:class:`CacheDamaged` if they do not match: nothing is published).

        A file output that the lookup found holding the cached bytes, and that is still that file (the same
        identity: :func:`_identity`), is left as it is: replacing a file by rename makes ext4 flush the new
        one first (~2 ms a file here), which was half of an unchanged recipe's re-run. Its modification time
        is set to now, as a write would, only if it is older than a file it was made from (the entry's
        reads, or a path in ``newer_than``: a recipe), so that make still sees it up to date; a file left
        untouched keeps its identity, so its hash stays in the memo."""
        from .paths import write_bytes_atomic
        from .publish import OutputSet

        with OutputSet() as outputs:
            touch = []  # set last, once every blob has been read and checked
            for hit, cwd in hits:
                base = cwd or "."
                for out in hit.outputs:
                    target = Path(base, out.path)
                    if out.kind == "file" and out.in_place is not None and _still(target, out.in_place):
                        if out.in_place[3] < _newest_mtime_ns([os.path.join(base, p) for p in hit.reads],
                                                              newer_than):
                            touch.append(target)
                        continue
                    if out.kind == "folder":
                        outputs.folder(target)
                    for rel, digest in out.files.items():
                        data = self.blob_bytes(digest, verify=digest not in out.verified)
                        write_bytes_atomic(target / rel if rel else target, data)
            for target in touch:
                os.utime(target)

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
