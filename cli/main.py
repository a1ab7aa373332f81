"""The ``bakekit`` console script: the command table, the exit codes, and the start of every command.

Exit codes (the README's table):
    0  success
    1  the bake failed: unreadable or invalid input, a failed write
    2  usage: a bad option value, an unknown name, a missing argument
    130, 143, 129  interrupted by SIGINT, SIGTERM, SIGHUP (128 + the signal's number): nothing was written

Every command's outputs form one :class:`bakekit.io.publish.OutputSet`, opened by the group around the
command: they are published together when it succeeds (with its depfile), and discarded on any error or
signal. SIGTERM and SIGHUP are handled as SIGINT is (:func:`_signals_as_interrupts`, here).

Every error is one line on stderr, ``bakekit CMD: error: MESSAGE``; no traceback reaches the user
(``BAKEKIT_DEBUG=1`` shows one for an internal error).

The click group itself is :mod:`bakekit_cli.group`, imported when a command is parsed. ``main`` first
offers the words to :func:`bakekit_cli.rerun.all_hits`: a ``bakekit run --cache`` whose every entry is a
cache hit is restored without importing click, numpy, OpenImageIO or any bake (anything else, or any
doubt, falls through to the group). For ``bakekit mesh`` (without ``--cache``, whose hit reads no mesh)
it first starts reading the leading HIGH and LOW words ahead (:mod:`bakekit.io.readahead`: a large OBJ is
read and scanned while the imports run). ``from bakekit_cli.main import cli`` still works (module
``__getattr__``).
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys

# name -> (module in this package, one-line help). Modules load only when their command runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "normal": ("normal", "Bake a tangent-space normal map from a height map."),
    "bump": ("bump", "Bake exact normals of an analytic bump function on a parametric surface."),
    "mesh": ("mesh", "Bake a high-poly mesh onto a low-poly mesh's UVs in MikkTSpace."),
    "lightvec": ("lightvec", "Bake RGB-encoded tangent-space light vectors for DOT3 bump mapping."),
    "preview": ("preview", "Render what an OpenGL consumer shows (DOT3, environment maps) to PNG."),
    "cubemap": ("cubemap", "Build six-face cube maps from panoramas, crosses, strips, faces or a scene."),
    "ibl": ("ibl", "Prefilter an environment for PBR: GGX chain, irradiance, SH and DFG LUT."),
    "compare": ("compare", "Compare two normal maps, images or cube maps, for CI regression checks."),
    "run": ("run", "Run several bakes from a TOML recipe, in parallel."),
    "bench": ("bench", "Measure every method's speed and accuracy; write a table and a chart."),
}

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
MAX_MESSAGE = 400  # characters of an error message shown; the middle of a longer one is elided
EXIT_GRACE_S = 15.0  # after an interrupt, seconds the normal shutdown may take before the process ends anyway
NOT_STAGED = ("bench",)  # its suites run bakes that publish as they go; the report itself is one set (bench.report)


@contextlib.contextmanager
def _signals_as_interrupts():
    """SIGTERM and SIGHUP raise :class:`bakekit.io.publish.Interrupted` (a KeyboardInterrupt), once, as SIGINT
    does; the previous handlers come back afterwards. Only in the main thread (where signals arrive)."""
    import threading

    from bakekit.io.publish import Interrupted

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = []

    def handler(signum, frame):
        if not fired:
            fired.append(signum)
            raise Interrupted(signum)

    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is not None:
            previous[signum] = signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def _end_anyway_after(seconds: float, code: int) -> None:
    """Make sure an interrupted process ends: if the normal shutdown (joining pool threads, a library's exit
    hooks) has not finished ``seconds`` after the interrupt was handled, exit with ``code`` at once.

    A KeyboardInterrupt can land between a lock's acquire and the ``with`` that releases it (inside
    ``concurrent.futures`` or a library), and the interpreter's exit then waits on that lock for ever. By
    the time this runs, the command's temporaries are removed and its error line is about to be printed;
    the daemon timer only cuts a hung exit short. Normal exits never wait for it.
    """
    import threading

    def end():
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)

    timer = threading.Timer(seconds, end)
    timer.daemon = True
    timer.start()


_GROUP_NAMES = ("cli", "BakekitGroup", "_available", "_staged", "_fail")


def __getattr__(name: str):
    """The click group's names, from :mod:`bakekit_cli.group` on first use (PEP 562)."""
    if name in _GROUP_NAMES:
        from . import group

        return getattr(group, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _exit_now(code: int) -> None:
    """End the process now: stdout and stderr flushed, the exit handlers run (:mod:`atexit`: logging's, a
    coverage tool's, multiprocessing's), then ``os._exit(code)``, which skips the rest of the interpreter's
    teardown (collecting and freeing every module and object it loaded: 40-60 ms after a 1024² mesh bake,
    ~5 ms after an all-hits re-run). Only in the console script's own process (:func:`_console_process`, the
    callers' check) and when no other non-daemon thread runs (the teardown would wait for it); otherwise,
    or if a flush fails (a closed pipe, a stream closed at start, which Python makes None), the ordinary
    ``sys.exit``, which reports that as it always has. What C code buffered in its own stdio (none of
    bakekit's libraries writes there) is not flushed by ``os._exit``."""
    import atexit
    import threading

    if not _flushed():
        sys.exit(code)
    others = [t for t in threading.enumerate() if t is not threading.current_thread() and not t.daemon]
    run_handlers = getattr(atexit, "_run_exitfuncs", None)  # CPython's: runs and clears them, as at exit
    if others or run_handlers is None:
        sys.exit(code)
    run_handlers()
    if not _flushed():  # a handler's own output, which the ordinary exit reports
        sys.exit(code)
    os._exit(code)


def _flushed() -> bool:
    """stdout and stderr flushed (True), or one could not be (None, closed, a broken pipe)."""
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is None:
                return False
            stream.flush()
    except Exception:  # noqa: BLE001 - any doubt: the ordinary exit (a Ctrl-C in a blocked write still interrupts)
        return False
    return True


def _exit_code(exc: SystemExit) -> int:
    """The status ``sys.exit(exc.code)`` would give (a message is printed and gives 1)."""
    if exc.code is None or isinstance(exc.code, bool):
        return int(bool(exc.code))
    if isinstance(exc.code, int):
        return exc.code & 0xFF
    print(exc.code, file=sys.stderr)
    return 1


def _console_process() -> bool:
    """Whether this process is the console script's (``bakekit`` or ``python -m bakekit_cli``), which may
    end without the teardown: not a caller (a test runner) that called :func:`main` in its own process."""
    entry = sys.modules.get("__main__")
    spec = getattr(entry, "__spec__", None)
    if spec is not None and spec.name == f"{__package__}.__main__":
        return True
    return os.path.basename(getattr(entry, "__file__", None) or "") in ("bakekit", "bakekit.exe")


BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1"}
"""Set for the process unless the user set them: bakekit runs its own row-block pool on every core
(:mod:`bakekit.parallel`), and the few large matrix products (the IBL convolution, Kaiser mips) run inside
it, so BLAS threads of their own would only contend with it; starting OpenBLAS's threads also cost 40-60 ms
of every command's start (numpy's import: 0.11-0.15 s with one thread, 0.18-0.19 s without the setting)."""


def main() -> None:  # the console script
    for name, value in BLAS_THREADS.items():
        os.environ.setdefault(name, value)  # before anything imports numpy
    args = sys.argv[1:]
    if args[:1] == ["run"] and any(a == "--cache" or a.startswith("--cache=") for a in args):
        from .rerun import all_hits

        code = all_hits(args)
        if code is not None:
            _end(code)
    if args[:1] == ["mesh"] and "--cache" not in args and not any(a.startswith("--cache=") for a in args):
        from bakekit.io import readahead  # HIGH (and LOW) read while click, numpy and the bake import

        readahead.start(readahead.leading_words(args[1:]), assembler_module="bakekit.io.obj")
    from .group import cli

    try:
        cli.main()
    except SystemExit as exc:
        if _console_process():
            _exit_now(_exit_code(exc))
        raise


def _end(code: int) -> None:
    """End the command with ``code``: without the teardown in the console script's process, else as
    ``sys.exit`` (a program that called :func:`main` in its own process goes on)."""
    if _console_process():
        _exit_now(code)
    sys.exit(code)
