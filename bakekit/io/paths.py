"""Paths: atomic writes, output-versus-input checks, depfiles. The only place bakekit renames files.

An output is written to a temporary file in its own folder (``.bkPID-XXXXXX.EXT``, so a writer that picks
its format from the extension sees the real one) and renamed over the target only when complete, together
with the other outputs of its bake (:mod:`bakekit.io.publish`). A failed or interrupted write removes the
temporary file and leaves any previous output untouched.
"""
from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator
from pathlib import Path

from ..errors import BakeError, OptionError


def check_readable_file(path: str | os.PathLike, what: str = "input") -> Path:
    """Return ``path`` as a Path if it is an existing regular file, else raise :class:`BakeError` saying what
    it is instead: missing, a loop of symbolic links, a dangling link, a folder, a FIFO or a device."""
    import errno
    import stat

    p = Path(path)
    article = "an" if what[:1].lower() in "aeiou" else "a"
    try:
        st = os.stat(p)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise BakeError(f"{p}: a loop of symbolic links") from None
        if exc.errno == errno.ENOENT and os.path.islink(p):
            raise BakeError(f"{p}: a symbolic link to a missing file ({os.readlink(p)})") from None
        if exc.errno == errno.ENOENT:
            raise BakeError(f"{p}: no such file") from None
        if exc.errno == errno.ENOTDIR:
            raise BakeError(f"{p}: no such file (a part of the path is not a folder)") from None
        raise BakeError(f"{p}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise BakeError(f"{p}: is a directory, expected {article} {what} file")
    if not stat.S_ISREG(st.st_mode):
        kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(st.st_mode) else "a character device" if stat.S_ISCHR(st.st_mode)
                else "a block device" if stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
                else "not a regular file")
        raise BakeError(f"{p}: is {kind}, expected {article} {what} file (bakekit reads regular files only)")
    if not os.access(p, os.R_OK):
        raise BakeError(f"{p}: permission denied")
    return p


def check_outputs(outputs: Iterable[str | os.PathLike | None], inputs: Iterable[str | os.PathLike | None]) -> None:
    """Refuse to write onto an input, or twice onto one path (:class:`OptionError`).

    Also refuses an output whose folder does not exist or is not writable, or that names a directory,
    before any work is done.
    """
    seen: dict[str, str] = {}
    input_keys = {_key(p): str(p) for p in inputs if p is not None}
    for out in outputs:
        if out is None:
            continue
        k = _key(out)
        if k in input_keys:
            raise OptionError(f"{out}: output would overwrite the input {input_keys[k]}")
        if k in seen:
            raise OptionError(f"{out}: named as an output twice")
        seen[k] = str(out)
        p = Path(out)
        if p.is_dir():
            raise BakeError(f"{p}: is a directory, expected an output file")
        folder = p.parent if str(p.parent) else Path(".")
        if not folder.is_dir():
            raise BakeError(f"{p}: folder {folder} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise BakeError(f"{p}: folder {folder} is not writable")


def _key(path: str | os.PathLike) -> str:
    p = Path(path)
    try:
        st = p.stat()
        return f"inode:{st.st_dev}:{st.st_ino}"
    except OSError:
        return "path:" + os.path.realpath(p)


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path for ``target`` (beside it, keeping its extension); publish it on success.

    Inside an open :class:`bakekit.io.publish.OutputSet` the temporary joins that set and becomes
    ``target`` only when the whole set publishes; otherwise it is renamed onto ``target`` when the block
    ends. On any exception (including KeyboardInterrupt) the temporary file is removed and the exception
    propagates; ``target`` is untouched.
    """
    from .publish import OutputSet

    target = Path(target)
    with OutputSet.join() as outputs:
        tmp_path = outputs.file(target)
        try:
            yield tmp_path
        except OSError as exc:
            outputs.forget(tmp_path)
            raise BakeError(f"{target}: cannot write: {exc.strerror or exc}") from None
        except BaseException:
            outputs.forget(tmp_path)
            raise


def write_bytes_atomic(target: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically (see :func:`atomic_path`)."""
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def write_depfile(depfile: str | os.PathLike, outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike]) -> None:
    """Write a Make rule ``output...: input...`` naming every file read, spaces escaped as Make wants."""
    outs = " ".join(_make_escape(str(o), target=True) for o in outputs)
    ins = " ".join(_make_escape(str(i)) for i in dict.fromkeys(str(i) for i in inputs))
    write_bytes_atomic(depfile, f"{outs}: {ins}\n".encode())


def _make_escape(path: str, target: bool = False) -> str:
    """A path as GNU Make reads it in a rule: backslash, space, ``#`` and ``:`` escaped, ``$`` doubled, and
    in a target ``%`` escaped too (a target with a bare ``%`` is a pattern; a prerequisite keeps it literally)."""
    out = path.replace("\\", "\\\\")
    for ch in " #:" + ("%" if target else ""):
        out = out.replace(ch, "\\" + ch)
    return out.replace("$", "$$")


def check_depfile(depfile: str | os.PathLike | None, outputs, inputs) -> None:
    """Refuse a depfile path that is one of the bake's inputs or outputs, or whose folder is missing."""
    if depfile is None:
        return
    taken = {_key(p): str(p) for p in list(inputs) + list(outputs) if p is not None}
    if _key(depfile) in taken:
        raise OptionError(f"{depfile}: is also a file this bake reads or writes ({taken[_key(depfile)]})", "depfile")
    check_outputs([depfile], [])
