"""Reading a large OBJ ahead, while the interpreter is still starting.

A whole ``bakekit mesh`` run spends its first ~0.25 s importing numpy, click and the bake modules, on one
core; reading and scanning a 500k-triangle OBJ (74 MB) costs about as much, and the scan
(:mod:`bakekit._objparse`) runs without the GIL. So the console script hands the command's leading words
to :func:`start` before those imports: each one naming a large ``.obj`` file is read, scanned (on every
core: leaving one to the imports measured slower, 0.60-0.93 s against 0.60-0.69 s for the whole 1024² bake
of a 517k-triangle OBJ, since the main thread soon waits for the mesh) and assembled on a thread of its own, and
:func:`bakekit.io.obj.read_obj` then takes the mesh (:func:`take`) instead of reading the file again.

A read-ahead never changes what a command reads, only when: :func:`take` returns a result only for the
same file, unchanged (its device, inode, size, modification and change times equal before the read, after
it and at the take). A file changed less than 2 s before the read-ahead began is not read ahead (git's
"racy clean" rule: a rewrite within the same clock tick, 2 s on FAT, would keep every one of those numbers;
after 2 s any change moves a time). For anything else (not read ahead, changed meanwhile, unreadable, the scan not built)
it returns None and the reader reads the file itself, reporting its errors as always. The thread blocks
SIGINT, SIGTERM and SIGHUP (they belong to the main thread) and is a daemon: a command that ends before it
takes the result does not wait for it.

This module imports neither numpy nor any bake: it runs before them.
"""
from __future__ import annotations

import os
import stat
import threading
import time

from ..parallel import _leave_signals_to_main, available_cpus  # light: ~1 ms, imported on the main thread

try:
    from .. import _objparse
except ImportError:  # not built: nothing is read ahead (the reader's reference scan does everything)
    _objparse = None

MIN_BYTES = 8 << 20  # smaller files read faster than a thread starts to pay back
RACY_MARGIN_NS = 2_000_000_000  # a file changed this close before its read-ahead is not read ahead (below)
_pending: dict[tuple, tuple[threading.Thread, list, str]] = {}  # (device, inode) -> (thread, result, path)
_assembler: list = []  # the OBJ reader's assembly (path, bytes, scan result) -> MeshData
_assembler_known = threading.Event()


def set_assembler(assemble) -> None:
    """Called by :mod:`bakekit.io.obj` when it is imported: how a scan becomes a mesh (numpy's work, done on
    the read-ahead thread). This module imports no reader itself: the console script names the assembly's
    module to :func:`start`, which a thread imports when it gets there first, so the dependency runs one
    way."""
    _assembler[:] = [assemble]
    _assembler_known.set()


def normalised_lines(data: bytes) -> bytes:
    """``data`` with CR and CRLF line ends as LF, backslash continuations joined, ending with a newline
    (``data`` itself when it is so already: no copy). The OBJ scan's input (:mod:`bakekit.io.obj`)."""
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    if b"\\" in data and b"\\\n" in data:  # a backslash continues a line (memchr first: most files have none)
        data = data.replace(b"\\\n", b" ")
    if not data.endswith(b"\n"):
        data += b"\n"
    return bytes(data)


def _identity(st: os.stat_result) -> tuple:
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


def leading_words(words: list[str]) -> list[str]:
    """The words before the first option (``bakekit mesh HIGH LOW -o ...``: HIGH and LOW)."""
    leading = []
    for word in words:
        if word.startswith("-"):
            break
        leading.append(word)
    return leading


def start(paths: list[str], assembler_module: str | None = None) -> None:
    """Read and scan, each on a thread of its own, those of ``paths`` that are regular ``.obj`` files of at
    least :data:`MIN_BYTES` bytes (anything else is left to the reader).

    ``assembler_module``: the module that registers the assembly (:func:`set_assembler`; the console script
    names ``bakekit.io.obj``). A thread whose scan is done before the main thread has imported it imports
    it itself, so the assembly starts at once instead of when the main thread's imports reach the reader
    (0.05-0.07 s later for a 517k-triangle OBJ, while the other core idled). Its imports (numpy, the mesh
    arrays) form no cycle with the main thread's, so the two threads only take turns. Without it the thread
    waits for the import."""
    if _objparse is None:
        return
    for path in paths:
        if not path.lower().endswith(".obj"):
            continue
        try:
            st = os.stat(path)
        except OSError:
            continue
        key = (st.st_dev, st.st_ino)  # the file, however the reader later names it
        if not stat.S_ISREG(st.st_mode) or st.st_size < MIN_BYTES or key in _pending:
            continue
        holder: list = []
        thread = threading.Thread(target=_read, args=(path, holder, assembler_module), name="bakekit-readahead",
                                  daemon=True)
        _pending[key] = (thread, holder, os.path.abspath(path))
        thread.start()


def _read(path: str, holder: list, assembler_module: str | None = None) -> None:
    """The thread: ``holder`` gets ``(identity, text, scan result, mesh)``, or nothing on any failure. ``text``:
    the normalised bytes of a file read whole, or only its o/g lines' bytes for one scanned as it was read
    (``_objparse.scan_obj_fd``, the usual case: the text takes no memory of its own). ``mesh``: the
    :class:`MeshData` assembled from a scan that read the file (numpy's work: the thread imports the
    assembly's module if the main thread has not yet), else None (the reader then takes over from the scan's answer, with the whole text)."""
    _leave_signals_to_main()
    cpus = available_cpus()
    try:
        started_ns = time.time_ns()
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            if max(st.st_mtime_ns, st.st_ctime_ns) >= started_ns - RACY_MARGIN_NS:
                return  # changed just now: a rewrite in the same clock tick would keep every stat number
            before = _identity(st)
            streamed = _objparse.scan_obj_fd(f.fileno(), st.st_size, cpus)  # scanned as it is read
            read = None
            if streamed is None:  # read it whole: text to normalise, or a file the scan hands over
                read = _objparse.read_file(f.fileno(), st.st_size, cpus)  # a final newline added; huge pages
                if read is None:
                    return
            if _identity(os.fstat(f.fileno())) != before:
                return
        if streamed is not None:
            result, buf = streamed  # buf: the o/g lines' bytes, where the result's name offsets point
        else:
            data, plain = read  # plain: checked by each reading thread on the bytes it just read
            buf = data if plain else normalised_lines(bytes(data))
            del read, data
            result = _objparse.scan_obj(buf, cpus)
        mesh = None
        if not isinstance(result, int):
            if assembler_module is not None and not _assembler_known.is_set():
                import importlib

                importlib.import_module(assembler_module)  # registers the assembly (set_assembler)
            _assembler_known.wait()  # set when bakekit.io.obj is imported, which every take() follows
            mesh = _assembler[0](path, buf, result)
        holder.append((before, buf, result, mesh))
    except Exception:  # noqa: BLE001 - the reader reads the file again and reports whatever this met
        holder.clear()


def take(path: str | os.PathLike) -> tuple[object, object, object] | None:
    """The read-ahead of ``path``: ``(its text (a bytes-like buffer: see _read), the scan's result, the mesh or
    None)``, if it was read ahead and is unchanged since; otherwise None. Waits for the thread when it is
    still reading."""
    if not _pending:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None
    entry = _pending.pop((st.st_dev, st.st_ino), None)
    where = os.path.abspath(os.fspath(path))
    for key in [k for k, e in _pending.items() if e[2] == where]:  # read ahead, then replaced by another file
        del _pending[key]
    if entry is None:
        return None
    thread, holder, _ = entry
    thread.join()
    if not holder:
        return None
    identity, buf, result, mesh = holder[0]
    try:
        if _identity(os.stat(path)) != identity:
            return None
    except OSError:
        return None
    return buf, result, mesh
