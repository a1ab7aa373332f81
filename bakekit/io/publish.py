"""Publishing a bake's outputs as one set: stage everything beside its target, then rename it all at once.

A bake writes every output (files, and whole folders such as a cube-face folder or a mip/UDIM/IBL set) to
*temporaries* in the target's own folder, and publishes them only when everything is written and checked,
in one short final step with SIGINT/SIGTERM/SIGHUP held off (a signal that arrives there is acted on
once the step is over):

* a **file** is renamed onto its target (``rename(2)``: atomic per file);
* a **folder** is swapped with its target in one step (Linux ``renameat2(RENAME_EXCHANGE)``; elsewhere,
  rename the old folder aside, rename the new one in, remove the old one), so a reader sees the whole old
  set or the whole new set, never a mix. Two processes publishing the same folder leave one complete set
  (the last one's). A folder output belongs to the bake as a whole: its previous content goes.
* the files of one set are renamed in a tight loop, holding an ``flock`` on each target folder so that two
  bakes of the same targets do not interleave their renames. Only a SIGKILL (or a crash) can cut that loop
  short; for it, a set of two or more targets first writes a small journal into each target folder, and the
  next bake that stages into any of those folders finishes the renames (the new set, complete) before it
  starts (:func:`remove_stale_temporaries`).

On any failure, exception or signal before that step, every temporary is removed and the previous outputs
stay byte for byte; a disk that fills up leaves no new file or folder behind.

The library's bakes are decorated with :func:`publishes`. Usage ( ``bakekit.io.paths.atomic_path`` and every writer built on it join the
innermost open set, so a writer needs no change)::

    from bakekit.io.publish import OutputSet

    with OutputSet() as outputs:                    # or outputs = OutputSet.join(): the open set, if any
        write_image(normal_path, ...)                # staged: renamed only when the set publishes
        faces = outputs.folder(cube_dir, marker="cubemap.json")   # a temporary folder beside cube_dir
        for name, face in ...:
            write_image(cube_dir / name, face)       # lands in the temporary folder (no temp of its own)
        tmp = outputs.file(extra_path)               # an explicit temporary for a writer of your own
        ...
    # leaving the block without an exception publishes; an exception (or a signal) discards everything

``OutputSet()`` always opens a new set (a command, or each entry ``bakekit run`` runs in-process);
``OutputSet.join()`` joins the innermost open set if there is one (a library bake called by a command
publishes with the command's depfile) and otherwise opens its own. Only the set that opened publishes.

Temporary names are short, whatever the target's length (a 255-byte output name works):
``.bk<PID>-<6 random>[<ext>]`` for a file (the target's extension kept, so a writer that picks its format
from it sees the real one), ``.bk<PID>-<6 random>.d`` for a folder. After a SIGKILL, where nothing can be
cleaned, the next bake staging into the same folder removes the temporaries of this form whose process
(the PID in the name) no longer exists on this machine: nothing else is ever removed.

Fault injection (tests only): ``BAKEKIT_FAULT=POINT[@N]:ACTION`` makes the process pause or signal itself
at a point of the write. POINT: ``staged`` (a temporary was just created, before anything is written in
it; the N-th, default 1st), ``written`` (everything is written and checked, before the first rename),
``renamed`` (inside the final step, after the first rename: only SIGKILL can act there). ACTION: ``pause``
(write ``$BAKEKIT_FAULT_MARKER``, then sleep 60 s, to be signalled from outside), ``int``, ``term``, ``hup``
(send that signal to itself), ``kill`` (SIGKILL), ``fail`` (raise ``OSError(ENOSPC)``).
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import signal
import threading
import time
from collections.abc import Iterable
from pathlib import Path

from ..errors import BakeError, OptionError

TEMP_PREFIX = ".bk"
_TEMP_NAME = re.compile(r"^\.bk(\d{1,10})-[a-z0-9]{6}(\.[^/]{0,16})?$")
_MAX_EXT = 16
_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)

_stack: list[OutputSet] = []  # the open sets of this process, innermost last
_abandoned: set[Path] = set()  # folder targets of discarded sets: nothing of this process writes into them
_stack_lock = threading.RLock()


class OutputSet:
    """Every output of one bake, staged as temporaries beside their targets, published together.

    Use as a context manager (publishes on a clean exit, discards on any exception) or call
    :meth:`publish` / :meth:`discard` yourself. Thread-safe: the writer threads of one bake may stage
    into the same set.
    """

    def __init__(self):
        self._pid = os.getpid()
        self._files: list[tuple[Path, Path]] = []  # (temporary, target), in staging order
        self._folders: list[tuple[Path, Path]] = []  # (temporary folder, target folder)
        self._lock = threading.RLock()
        self._cleaned: set[str] = set()  # folders already swept for stale temporaries
        self._state = "open"  # open -> published | discarded, or open -> publishing (renames begun) -> published
        self._owner = True
        self._parent: OutputSet | None = None

    # -- opening ----------------------------------------------------------------------------------
    @classmethod
    def join(cls) -> OutputSet:
        """The innermost open set of this process (its owner publishes it), or a new one of its own."""
        outer = current()
        if outer is None:
            return cls()
        view = cls.__new__(cls)
        view.__dict__.update(_joined=outer, _owner=False)
        return view

    def __enter__(self) -> OutputSet:
        if self._owner:
            with _stack_lock:
                _stack.append(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._owner:
            return  # the set we joined publishes (or discards) when its owner's block ends
        try:
            if exc_type is None:
                self.publish()
            else:
                self.discard()
        finally:
            with _stack_lock:
                if self in _stack:
                    _stack.remove(self)

    def _real(self) -> OutputSet:
        return self.__dict__.get("_joined", self)

    # -- staging ----------------------------------------------------------------------------------
    def file(self, target: str | os.PathLike) -> Path:
        """A new empty temporary file for ``target`` (beside it, or inside a staged folder that holds it);
        it becomes ``target`` when the set publishes."""
        real = self._real()
        if real is not self:
            return real.file(target)
        target = Path(target)
        with self._lock:
            self._check_open()
            inside = self._staged_folder_of(target)
            if inside is not None:  # the folder is itself a temporary: write the final name in it
                path = inside / target.name
                try:
                    with open(path, "xb"):
                        pass
                except FileExistsError:
                    raise BakeError(f"{target}: named as an output twice") from None
                except OSError as exc:
                    raise BakeError(f"{target}: cannot create a file in {target.parent}: {exc.strerror}") from None
                _fault("staged")
                return path
            folder = _folder_of(target)
            if _abandoned and threading.current_thread() is not threading.main_thread() \
                    and _resolve_folder(folder) in _abandoned:  # a writer thread outliving its interrupted bake
                raise BakeError(f"{target}: its bake was interrupted; the folder is not written")
            self._sweep(folder)
            ext = "".join(target.suffixes[-1:])
            ext = ext if len(ext) <= _MAX_EXT else ""
            for _ in range(100):
                tmp = folder / f"{TEMP_PREFIX}{os.getpid()}-{_random6()}{ext}"
                try:
                    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
                except FileExistsError:
                    continue
                except OSError as exc:
                    raise BakeError(f"{target}: cannot create a file in {folder}: {exc.strerror}") from None
                os.close(fd)
                break
            else:  # pragma: no cover - a hundred collisions of 36**6 names
                raise BakeError(f"{target}: cannot create a temporary file in {folder}")
            self._files.append((tmp, target))
        _fault("staged")
        return tmp

    def folder(self, target: str | os.PathLike, marker: str | None = None) -> Path:
        """A new empty temporary folder for the folder ``target``; write the files of ``target`` into it
        (through :meth:`file` or any writer, by their final names under ``target``).

        When the set publishes, the folder replaces ``target`` as a whole. ``marker`` (say
        ``"cubemap.json"``): an existing non-empty ``target`` is replaced only if it holds this file (it
        is a previous output of the same kind), else :class:`OptionError`; check it up front with
        :func:`check_output_folder`.
        """
        real = self._real()
        if real is not self:
            return real.folder(target, marker)
        target = _resolve_folder(Path(target))
        check_output_folder(target, marker)
        with self._lock:
            self._check_open()
            parent = _folder_of(target)
            self._sweep(parent)
            if target.is_dir():
                self._sweep(target)  # a writer killed while writing into the previous folder itself
            for _ in range(100):
                tmp = parent / f"{TEMP_PREFIX}{os.getpid()}-{_random6()}.d"
                try:
                    os.mkdir(tmp, 0o700)
                except FileExistsError:
                    continue
                except OSError as exc:
                    raise BakeError(f"{target}: cannot create a folder in {parent}: {exc.strerror}") from None
                break
            else:  # pragma: no cover
                raise BakeError(f"{target}: cannot create a temporary folder in {parent}")
            self._folders.append((tmp, target))
            _abandoned.discard(target)
        _fault("staged")
        return tmp

    def staged(self, target: str | os.PathLike) -> Path | None:
        """Where ``target`` is being written (its temporary), or None if it is not staged here."""
        real = self._real()
        target = Path(target)
        with real._lock:
            for tmp, t in real._files:
                if t == target:
                    return tmp
            inside = real._staged_folder_of(target)
            return inside / target.name if inside is not None else None

    def forget(self, temporary: str | os.PathLike) -> None:
        """Remove one staged temporary (its writer failed) and drop it from the set."""
        real = self._real()
        temporary = Path(temporary)
        with real._lock:
            real._files = [(t, g) for t, g in real._files if t != temporary]
        with contextlib.suppress(OSError):
            temporary.unlink()

    @property
    def targets(self) -> list[Path]:
        real = self._real()
        return [t for _, t in real._files] + [t for _, t in real._folders]

    # -- the end --------------------------------------------------------------------------------
    def publish(self) -> None:
        """Check every temporary, then rename them all onto their targets in one step (signals blocked).

        Raises :class:`BakeError` (after discarding everything) if a temporary is missing or a rename
        fails before the first target changed.
        """
        real = self._real()
        if real is not self or self._state != "open":
            return
        try:
            self._publish()
        except BaseException:
            # a signal (or any error) before the first rename: nothing was replaced, and no temporary may
            # stay. Once the renames have begun the set is "publishing" (nothing discards it): its journals
            # finish it (the next bake into a folder rolls it forward), or _publish says what was replaced.
            if self._state == "open":
                self.discard()
            raise

    def _publish(self) -> None:
        with self._lock:
            if not self._files and not self._folders:
                self._state = "published"
                return
            for tmp, target in self._files:
                if not tmp.is_file():
                    self.discard()
                    raise BakeError(f"{target}: the bake did not write it")
            _fault("written")
            mask = 0o644 & ~_umask()
            with _signals_blocked() as pending, _folder_locks([t for _, t in self._files]):
                if _guard and not _guard[0]():
                    self.discard()
                    raise Interrupted(signal.SIGTERM)
                try:
                    for tmp, _ in self._files:
                        os.chmod(tmp, mask)
                    for tmp, _ in self._folders:
                        os.chmod(tmp, 0o755 & ~_umask())
                except OSError as exc:
                    self.discard()
                    raise BakeError(f"{tmp}: cannot set its permissions: {exc.strerror}") from None
                first = True
                done = []
                journals = _write_journals(self._files, self._folders)
                self._state = "publishing"  # from here the journals, not discard(), finish the set
                try:
                    for tmp, target in self._files:
                        os.replace(tmp, target)
                        done.append(target)
                        if first:
                            first = False
                            _fault("renamed")
                    for tmp, target in self._folders:
                        _swap_in(tmp, target)
                        done.append(target)
                        if first:
                            first = False
                            _fault("renamed")
                except OSError as exc:
                    _remove_all(journals)
                    self._state = "open"  # a rename refused: the set is discarded (what was replaced, said)
                    self.discard()
                    what = done and f" ({len(done)} of {len(self._files) + len(self._folders)} outputs were " \
                                    f"already replaced)" or ""
                    raise BakeError(f"{target}: cannot publish: {exc.strerror or exc}{what}") from None
                _remove_all(journals)
                self._state = "published"
        if pending:
            raise Interrupted(pending[0], published=True)

    def discard(self) -> None:
        """Remove every temporary of the set (signals blocked meanwhile); the targets stay as they were."""
        import shutil  # here, not at the top: shutil imports bz2 and lzma (~3 ms of every start)

        real = self._real()
        if real is not self or self._state != "open":
            return
        with self._lock, _signals_blocked(consume=False):
            for tmp, _ in self._files:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
            for tmp, target in self._folders:
                shutil.rmtree(tmp, ignore_errors=True)
                _abandoned.add(target)
            self._state = "discarded"

    # -- helpers --------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._state != "open":
            raise BakeError(f"the output set was already {self._state}")
        if os.getpid() != self._pid:
            raise BakeError("an output set cannot be used in another process")

    def _staged_folder_of(self, target: Path) -> Path | None:
        """Where files under a staged folder go: its temporary, or the same subfolder inside it (made)."""
        parent = _resolve_folder(_folder_of(target))
        for tmp, folder in self._folders:
            if folder == parent:
                return tmp
            try:
                rel = parent.relative_to(folder)
            except ValueError:
                continue
            sub = tmp / rel
            sub.mkdir(parents=True, exist_ok=True)
            return sub
        return None

    def _sweep(self, folder: Path) -> None:
        key = str(folder)
        if key not in self._cleaned:
            self._cleaned.add(key)
            remove_stale_temporaries(folder)


class Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised as SIGINT's KeyboardInterrupt is (``signum`` says which).

    ``published``: the signal arrived during the final step; the outputs were published, complete.
    """

    def __init__(self, signum: int = signal.SIGINT, published: bool = False):
        super().__init__(signum)
        self.signum = signum
        self.published = published


def publishes(bake):
    """Decorator for a file-to-file bake (``bakekit/bakes/*.py``): every output it writes, through any writer,
    is staged in one :class:`OutputSet` (the caller's, if one is open: a command publishes its bake's
    outputs with its depfile) and published only when the bake returns; an exception discards them all."""
    import functools

    @functools.wraps(bake)
    def staged(*args, **kwargs):
        with OutputSet.join():
            return bake(*args, **kwargs)

    return staged


def current() -> OutputSet | None:
    """The innermost open :class:`OutputSet` of this process, or None."""
    with _stack_lock:
        for s in reversed(_stack):
            if s._pid == os.getpid() and s._state == "open":
                return s
    return None


_guard: list = []


def set_publish_guard(still_wanted) -> None:
    """``still_wanted() -> bool``, asked inside the final step before the first rename; False discards the
    set and raises :class:`Interrupted` (SIGTERM). A ``bakekit run`` worker asks whether the run is alive,
    so that nothing publishes after it died. ``None`` removes the guard."""
    _guard[:] = [still_wanted] if still_wanted is not None else []


def publish_current() -> None:
    """Publish the innermost open set now (a command, once its depfile is written and before it prints
    its summary); its owner's block then has nothing left to do. No-op without an open set."""
    outputs = current()
    if outputs is not None:
        outputs.publish()


def check_output_folder(target: str | os.PathLike, marker: str | None = None,
                        inputs: Iterable[str | os.PathLike | None] = ()) -> None:
    """Refuse, before any work, a folder output that cannot be replaced as a whole (:class:`OptionError`):
    a file in its place; (with ``marker``) a non-empty folder without that file, which is not a previous
    output of this kind (a folder that did not write it); a folder that holds one of ``inputs`` (replacing
    it would destroy the source). Also refuses a missing or unwritable parent (:class:`BakeError`)."""
    target = _resolve_folder(Path(target))
    if target.exists() and not target.is_dir():
        raise OptionError(f"{target}: exists and is not a folder; this output is a folder", "output")
    parent = _folder_of(target)
    if not parent.is_dir():
        raise BakeError(f"{target}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BakeError(f"{target}: folder {parent} is not writable")
    root = os.path.realpath(target)
    for source in inputs:
        if source is not None:
            real = os.path.realpath(source)
            if real == root or real.startswith(root + os.sep):
                raise OptionError(f"{target}: holds the input {source}; the folder is replaced as a whole, which "
                                  f"would overwrite the input", "output")
    if marker is not None and target.is_dir() and not (target / marker).is_file():
        with os.scandir(target) as it:
            if any(True for _ in it):
                raise OptionError(f"{target}: a folder holding other files and no {marker} (bakekit did not write "
                                  f"it); an output folder is replaced as a whole: name a new or empty folder",
                                  "output")


def remove_stale_temporaries(folder: str | os.PathLike) -> list[str]:
    """Remove the temporaries in ``folder`` left by bakekit processes that died (SIGKILL, power loss):
    names ``.bk<PID>-<6 random>...`` whose PID is not a live process here. Returns the names removed.

    A dead process's publish journal (:func:`_write_journals`) is acted on first: the renames it did not
    get to are done, so the set it was publishing ends complete (:func:`_roll_forward`)."""
    import shutil  # here, not at the top: shutil imports bz2 and lzma (~3 ms of every start)

    removed = []
    try:
        with os.scandir(folder) as it:
            names = [e.name for e in it if e.name.startswith(TEMP_PREFIX)]
    except OSError:
        return removed
    for name in [n for n in names if n.endswith(JOURNAL_EXT)]:  # first: finish a set a SIGKILL cut short
        m = _TEMP_NAME.match(name)
        if m is not None and not process_alive(int(m.group(1))):
            _roll_forward(Path(folder) / name)
            removed.append(name)
    names = [n for n in names if not n.endswith(JOURNAL_EXT)]
    for name in names:
        m = _TEMP_NAME.match(name)
        if m is None or process_alive(int(m.group(1))):
            continue
        path = os.path.join(folder, name)
        try:
            if os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path)
            else:
                os.unlink(path)
            removed.append(name)
        except OSError:
            pass
    return removed


def is_temporary_name(name: str) -> bool:
    """True for a name this module gives its temporaries."""
    return _TEMP_NAME.match(name) is not None


# ---------------------------------------------------------------------------------------------------
# The publish journal: a set that a SIGKILL cut short is finished by the next bake
# ---------------------------------------------------------------------------------------------------
JOURNAL_EXT = ".publish"


def _identity(path) -> tuple[int, int, int, int] | None:
    """``(st_dev, st_ino, st_size, st_ctime_ns)`` of ``path`` itself (not a link's target), or None if
    nothing is there. The change time moves with every rename, write, chmod or utime of the file, so an
    equal identity means untouched since it was taken (an inode number alone can be reused)."""
    try:
        st = os.lstat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_ctime_ns


def _write_journals(files, folders) -> list[Path]:
    """Before the renames of a set of two or more targets, write what they will be into every target folder.

    Only SIGKILL (or a crash) can stop the rename loop part-way, leaving some targets new and some old. The
    journal ``.bk<PID>-<6 random>.publish`` names each pair with the identity (device, inode) of the
    temporary (what the target will be) and of the target now (what it was), so that whoever finds the
    journal of a dead process can tell, pair by pair, whether the rename happened, and do it if not (the
    temporaries were complete and checked before the journal was written). Every target folder gets a
    copy, so the next bake into any of them finishes the set. A journal is not synced: it covers the
    process dying, not the machine. Returns the copies written (none for a single target).
    """
    pairs = [(tmp, target, False) for tmp, target in files] + [(tmp, target, True) for tmp, target in folders]
    if len(pairs) < 2:
        return []
    import json

    folders_of = sorted({str(_resolve_folder(_folder_of(Path(target)))) for _, target, _ in pairs})
    copies = [Path(f) / f"{TEMP_PREFIX}{os.getpid()}-{_random6()}{JOURNAL_EXT}" for f in folders_of]
    entries = [{"tmp": os.path.abspath(tmp), "target": os.path.abspath(target), "folder": is_folder,
                "new": _identity(tmp), "old": _identity(target)} for tmp, target, is_folder in pairs]
    text = json.dumps({"format": "bakekit-publish-journal", "pairs": entries,
                       "copies": [str(c) for c in copies]}).encode()
    written = []
    for copy in copies:
        try:
            fd = os.open(copy, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except OSError:
            continue  # no journal here: the other copies still cover the set
        try:
            complete = os.write(fd, text) == len(text)
        except OSError:
            complete = False  # a full disk: this copy is dropped, the renames go on
        finally:
            os.close(fd)
        if complete:
            written.append(copy)
        else:
            _remove_all([copy])
    return written


def _roll_forward(journal: Path) -> None:
    """Finish the renames a dead process's journal lists, then remove every copy of the journal.

    A pair is renamed only if its temporary is still exactly what the journal recorded and its target too
    (:func:`_identity`: nothing has renamed, written or touched either since); anything else is left as
    it is: a pair already done (its old folder, exchanged to the temporary's name, goes with the dead
    process's other temporaries), or a target something else replaced or touched since. A journal cut
    short (the process died writing it, before any rename) is just removed.
    """
    import json

    try:
        data = json.loads(journal.read_bytes())
        pairs = data["pairs"]
        copies = [Path(c) for c in data["copies"]]
    except (OSError, ValueError, KeyError, TypeError):
        _remove_all([journal])
        return
    with _folder_locks([p["target"] for p in pairs]):
        for p in pairs:
            tmp, target = Path(p["tmp"]), Path(p["target"])
            new = tuple(p["new"]) if p.get("new") else None
            old = tuple(p["old"]) if p.get("old") else None
            try:
                if new is None or _identity(target) != old or _identity(tmp) != new:
                    continue  # done already, replaced or touched since, or the temporary is gone
                if p["folder"]:
                    _swap_in(tmp, target)
                else:
                    os.replace(tmp, target)
            except OSError:
                continue
    _remove_all(copies + [journal])


def _remove_all(paths) -> None:
    for path in paths:
        with contextlib.suppress(OSError):
            os.unlink(path)


# ---------------------------------------------------------------------------------------------------
# Renames
# ---------------------------------------------------------------------------------------------------
_RENAME_NOREPLACE, _RENAME_EXCHANGE = 1, 2
_AT_FDCWD = -100


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(2)``; False if this system has none (then the caller falls back), OSError on failure."""
    import ctypes

    fn = _libc_renameat2()
    if fn is None:
        return False
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL) and flags:
        return False  # no renameat2, or a file system without exchange (some FUSE, old NFS)
    raise OSError(err, os.strerror(err), str(dst))


_LIBC: list = []


def _libc_renameat2():
    import ctypes

    if not _LIBC:
        fn = None
        with contextlib.suppress(OSError, AttributeError):
            fn = ctypes.CDLL(None, use_errno=True).renameat2
            fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
            fn.restype = ctypes.c_int
        _LIBC.append(fn)
    return _LIBC[0]


def _swap_in(tmp: Path, target: Path) -> None:
    """Put the folder ``tmp`` at ``target`` in one step; remove what was there."""
    import shutil  # here, not at the top: shutil imports bz2 and lzma (~3 ms of every start)

    for _ in range(10):
        if os.path.isdir(target) and not os.path.islink(target):
            if _renameat2(tmp, target, _RENAME_EXCHANGE):
                shutil.rmtree(tmp, ignore_errors=True)  # now the old folder
                return
            aside = tmp.with_name(tmp.name[:-2] + ".o")
            os.rename(target, aside)
            try:
                os.rename(tmp, target)
            except OSError:
                with contextlib.suppress(OSError):
                    os.rename(aside, target)
                raise
            shutil.rmtree(aside, ignore_errors=True)
            return
        try:
            if not _renameat2(tmp, target, _RENAME_NOREPLACE):
                os.rename(tmp, target)  # onto nothing (or an empty folder another bake just made)
            return
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
            # another bake published this folder meanwhile: swap with its set instead
    raise OSError(errno.EBUSY, "the folder keeps changing", str(target))


@contextlib.contextmanager
def _folder_locks(targets):
    """``flock`` every folder of ``targets`` (sorted, so two bakes never deadlock)."""
    import fcntl

    fds = []
    try:
        for folder in sorted({str(_folder_of(Path(t))) for t in targets}):
            try:
                fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
            except OSError:
                continue
            fds.append(fd)
            deadline = time.monotonic() + 2.0  # never wait forever (a lock held by this very process, say)
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        break  # publish unlocked: each rename is still atomic
                    time.sleep(0.005)
                except OSError:
                    break
        yield
    finally:
        for fd in fds:
            os.close(fd)  # closing releases the lock


@contextlib.contextmanager
def _signals_blocked(consume: bool = True):
    """Hold SIGINT, SIGTERM and SIGHUP off for the block: their Python handlers (which raise) are replaced
    by one that records the signal, so the block is never cut. With ``consume``, the recorded signals are
    yielded in a list the caller acts on afterwards; without, they are dropped (the caller is already
    unwinding from an interrupt). Only the main thread can do this; elsewhere the block runs as it is."""
    pending: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    recorded: list[int] = []

    def record(signum, frame):
        recorded.append(signum)

    previous = {}
    try:
        for s in _SIGNALS:
            previous[s] = signal.signal(s, record)
        yield pending
    finally:
        for s, old in previous.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)
        if consume:
            pending.extend(recorded)


# ---------------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------------
def _folder_of(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _resolve_folder(path: Path) -> Path:
    """A folder target as an absolute path, following a symbolic link to a folder (the link stays)."""
    p = Path(os.path.abspath(path))
    if p.is_symlink() and p.is_dir():
        return Path(os.path.realpath(p))
    return p


def _random6() -> str:
    alphabet = "abcdefghijklmnopqrstuvwxyz0123456789"
    return "".join(alphabet[b % 36] for b in os.urandom(6))


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs here. A zombie (ended, not yet reaped by its parent: ``kill(pid, 0)``
    still succeeds on it) is not alive; another user's process is (not ours to judge)."""
    if pid <= 0 or pid == os.getpid():
        return pid == os.getpid()
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            state = fh.read().rpartition(b")")[2].split()[0]  # the field after "(comm)", which may hold ")"
    except FileNotFoundError:
        return not os.path.isdir("/proc/self")  # reaped since kill(pid, 0), unless there is no /proc at all
    except (OSError, IndexError):
        return True  # /proc unreadable: kill(pid, 0) is all there is
    return state not in (b"Z", b"X")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_fault_counts: dict[str, int] = {}


def _fault(point: str) -> None:
    """The test hook (see the module docstring); nothing unless ``BAKEKIT_FAULT`` names ``point``."""
    fault = os.environ.get("BAKEKIT_FAULT")
    if not fault:
        return
    where, _, action = fault.partition(":")
    name, _, nth = where.partition("@")
    if name != point:
        return
    _fault_counts[point] = _fault_counts.get(point, 0) + 1
    if _fault_counts[point] != int(nth or 1):
        return
    if action == "pause":
        marker = os.environ.get("BAKEKIT_FAULT_MARKER")
        if marker:
            Path(marker).write_text(str(os.getpid()))
        end = time.monotonic() + 60
        while time.monotonic() < end:
            time.sleep(0.01)
    elif action in ("int", "term", "hup", "kill"):
        os.kill(os.getpid(), {"int": signal.SIGINT, "term": signal.SIGTERM, "hup": signal.SIGHUP,
                              "kill": signal.SIGKILL}[action])
        time.sleep(0.05)  # the handler runs here
    elif action == "fail":
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
