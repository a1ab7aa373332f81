"""``bakekit run RECIPE.toml [--jobs N]``: several bakes from one file, validated first, run in parallel.

Each ``[[bake]]`` entry names a ``command`` and gives its options as keys; the keys are read off the
command's own click parameters, so every command (including ones added later) works without changes
here. With ``--jobs`` > 1 entries run in worker processes that import bakekit once (forked from this
process, or from a forkserver that preloaded it), so twenty small bakes do not pay twenty start-ups;
with ``--jobs 1`` they run one after another in this process.
"""
from __future__ import annotations

import functools
import io
import json
import os
import signal
import sys
import time
from contextlib import redirect_stderr, redirect_stdout

import click

from .options import BakeCommand, report_options
from .rerun import _rel  # the one rule for a recipe path relative to the current folder (rerun stays click-free)
from bakekit.parallel import available_cpus

EPILOG = """Examples:
  bakekit run assets.toml --jobs 2
  bakekit run ci/regression.toml --json > results.json
"""

NOT_IN_RECIPES = ("run", "bench")
RESERVED = ("as_json",)  # run collects each entry's --json summary itself


# ---------------------------------------------------------------------------------------------------
# Reading a click command as a recipe schema
# ---------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def command_spec(name: str):
    """A :class:`bakekit.recipe.CommandSpec` for the ``bakekit NAME`` command, or None if there is none
    (read once per command: the commands do not change while the program runs)."""
    from bakekit.recipe import CommandSpec, ParamSpec

    from .main import COMMANDS, cli

    if name not in COMMANDS or name in NOT_IN_RECIPES:
        return None
    cmd = cli.get_command(None, name)
    if cmd is None:
        return None
    params, aliases = {}, {}
    positional = [p for p in cmd.params if isinstance(p, click.Argument)]
    order = 0
    for p in cmd.params:
        if p.name is None or getattr(p, "hidden", False) and not isinstance(p, click.Argument):
            continue
        is_arg = isinstance(p, click.Argument)
        params[p.name] = ParamSpec(
            name=p.name, convert=_converter(p), role=_role(cmd, p),
            positional=is_arg, required=bool(p.required), order=order,
        )
        order += 1
        if not is_arg:
            for opt in p.opts + p.secondary_opts:
                if opt.startswith("--"):
                    aliases.setdefault(opt[2:], p.name)
                    aliases.setdefault(opt[2:].replace("-", "_"), p.name)
    if len(positional) == 1 and "input" not in params:
        aliases["input"] = positional[0].name
        if positional[0].nargs == -1:
            aliases["inputs"] = positional[0].name
    return CommandSpec(name, params, aliases, reserved=tuple(r for r in RESERVED if r in params) + ("json",))


def _role(cmd: click.Command, p: click.Parameter) -> str:
    """``input``, ``output`` or ``value``: what the command declares for ``p`` with
    :func:`cli.options.recipe_roles` (help text and names play no part). A parameter that names no file
    needs no declaration (``value``); a path or positional one without a declaration is a programming error.
    """
    declared = getattr(cmd, "recipe_roles", None)
    if declared is None:
        raise TypeError(f"bakekit {cmd.name} declares no recipe roles (cli.options.recipe_roles)")
    if p.name in declared:
        return declared[p.name]
    if isinstance(p, click.Argument) or isinstance(p.type, (click.Path, click.File)):
        raise TypeError(f"bakekit {cmd.name}: parameter {p.name!r} may name a file but declares no recipe role "
                        "(cli.options.recipe_roles)")
    return "value"


def _scalar_words(p: click.Parameter, value) -> str:
    """One TOML scalar (or a list of numbers, for ``X,Y,Z`` and ``WxH`` types) as a command-line word,
    checked by the parameter's own click type. Raises ``ValueError`` naming what was expected."""
    t = p.type
    if isinstance(value, dict) or hasattr(value, "isoformat"):
        raise ValueError(f"expected {_expects(t)}, got a {'table' if isinstance(value, dict) else 'date'}")
    if isinstance(value, bool):
        if isinstance(t, click.types.BoolParamType):
            return "true" if value else "false"
        raise ValueError(f"expected {_expects(t)}, got {str(value).lower()}")
    if isinstance(t, (click.Path, click.File)):
        if not isinstance(value, str):
            raise ValueError(f"expected a path (a string), got {value!r}")
        if not value:
            raise ValueError("expected a path, got an empty string")
        return value
    if isinstance(t, click.types.IntParamType) and not isinstance(value, int):
        raise ValueError(f"expected an integer, got {value!r}")
    if isinstance(t, click.types.FloatParamType) and not isinstance(value, (int, float)):
        raise ValueError(f"expected a number, got {value!r}")
    if isinstance(value, list):
        if not value or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise ValueError(f"expected {_expects(t)}, got a list")
        candidates = [",".join(repr(v) for v in value), "x".join(repr(v) for v in value)]
    else:
        candidates = [value if isinstance(value, str) else repr(value)]
    last = None
    for word in candidates:
        try:
            t.convert(word, p, None)
            return word
        except click.BadParameter as exc:
            last = exc
    raise ValueError(last.format_message() if last else f"invalid value {value!r}")


def _expects(t) -> str:
    if isinstance(t, (click.Path, click.File)):
        return "a path (a string)"
    if isinstance(t, click.Choice):
        return "one of " + ", ".join(map(str, t.choices))
    if isinstance(t, click.types.IntParamType):
        return "an integer"
    if isinstance(t, click.types.FloatParamType):
        return "a number"
    if isinstance(t, click.types.BoolParamType):
        return "true or false"
    if isinstance(t, click.types.StringParamType):
        return "a string"
    return f"a value of the form {t.name}" if getattr(t, "name", None) else "a value"


def _converter(p: click.Parameter):
    """``value -> argument words`` for one click parameter (an option's words include its flag)."""
    is_arg = isinstance(p, click.Argument)
    flag = None if is_arg else next((o for o in p.opts if o.startswith("--")), p.opts[0])
    off = None if is_arg else next((o for o in p.secondary_opts if o.startswith("--")), None)

    def convert(value):
        if not is_arg and p.is_flag and not getattr(p, "_flag_needs_value", False):
            if getattr(p, "count", False):
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise ValueError(f"expected a count (an integer >= 0), got {value!r}")
                return [flag] * value
            if not isinstance(value, bool):
                raise ValueError(f"expected true or false, got {value!r}")
            if value:
                return [flag]
            return [off] if off else []
        if not is_arg and getattr(p, "_flag_needs_value", False) and isinstance(value, bool):
            return [flag] if value else []  # an option whose value is optional: true = the bare flag
        many = p.nargs == -1 or p.nargs > 1 or getattr(p, "multiple", False)
        if many:
            values = value if isinstance(value, list) else [value]
            if p.nargs > 1 and not getattr(p, "multiple", False):
                if len(values) != p.nargs:
                    raise ValueError(f"expected a list of {p.nargs} values, got {len(values)}")
                words = [_scalar_words(p, v) for v in values]
                return words if is_arg else [flag, *words]
            words = [_scalar_words(p, v) for v in values]
            if is_arg:
                return words
            return [w for word in words for w in (flag, word)]
        word = _scalar_words(p, value)
        return [word] if is_arg else [flag, word]

    return convert


# ---------------------------------------------------------------------------------------------------
# Running one entry (in a worker process, or here with --jobs 1)
# ---------------------------------------------------------------------------------------------------
_STATE = {"active": False, "interrupted": False, "parent": None, "forked_from_parent": False}


def _on_sigint(signum, frame):
    """In a worker: interrupt the running entry once; ignore SIGINT between entries and during cleanup."""
    if _STATE["active"] and not _STATE["interrupted"]:
        _STATE["interrupted"] = True
        raise KeyboardInterrupt


def _on_sigterm(signum, frame):
    """In a worker between entries (during one, cli/main.py's handler raises): leave at once."""
    os._exit(128 + signum)


def _parent_alive() -> bool:
    """Whether the ``bakekit run`` process that started this worker still runs. Dead also when it is a
    zombie (SIGKILLed, not yet reaped by its own parent: ``kill(pid, 0)`` still succeeds then) or when this
    worker was forked from it and has been re-parented since."""
    parent = _STATE["parent"]
    if parent is None:
        return True
    if _STATE["forked_from_parent"] and os.getppid() != parent:
        return False  # re-parented: the run has ended (this is known the moment it exits)
    from bakekit.io.publish import process_alive

    return process_alive(parent)


def _watch_parent() -> None:
    """A worker's daemon thread: when the ``bakekit run`` process is gone (SIGKILL, a crash), SIGTERM
    this worker's running entry, which discards its outputs, then end the worker; the caller's pipe is
    released."""
    while _parent_alive():
        time.sleep(0.1)
    if _STATE["active"]:
        os.kill(os.getpid(), signal.SIGTERM)  # the entry discards its outputs and ends
        while _STATE["active"]:
            time.sleep(0.02)
    os._exit(128 + signal.SIGTERM)  # idle: nobody will send more work (the pipes may never close)


def _worker_init(commands: list[str], parent: int | None = None) -> None:
    import importlib
    import threading

    from bakekit.io.publish import set_publish_guard

    signal.signal(signal.SIGINT, _on_sigint)
    signal.signal(signal.SIGTERM, _on_sigterm)
    signal.signal(signal.SIGHUP, _on_sigterm)
    if parent is not None:
        _STATE["parent"] = parent
        _STATE["forked_from_parent"] = os.getppid() == parent  # fork, not the forkserver
        _die_with_parent()
        set_publish_guard(_parent_alive)  # nothing publishes after the run has died
        threading.Thread(target=_watch_parent, name="bakekit-run-parent", daemon=True).start()
    # once per worker, not once per entry; OpenImageIO too (the bakes import it on their first read): an
    # interrupt during its import inside an entry aborts in its C++ bindings with a traceback, while here,
    # between entries, SIGINT is ignored
    for module in [*_library_modules(commands), "OpenImageIO"]:
        try:
            importlib.import_module(module)
        except Exception:  # noqa: BLE001 - the entry itself will report a broken command
            pass


def _die_with_parent() -> None:
    """Linux: SIGTERM this process when the process that forked it ends (prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def execute_entry(command: str, argv: list[str], cwd: str) -> tuple[int, str, str]:
    """Run ``bakekit COMMAND ARGV`` (with ``--json``) in ``cwd``; return ``(exit code, stdout, stderr)``."""
    from .main import cli

    cmd = cli.get_command(None, command)
    if cmd is not None and any(p.name == "as_json" for p in cmd.params):
        argv = [*argv, "--json"]  # the summary run collects (outputs, inputs, figures)
    out, err = io.StringIO(), io.StringIO()
    previous = os.getcwd()
    invoked = getattr(cli, "_invoked", None)  # the group remembers its subcommand; keep "run" for our errors
    code = 0
    if not _parent_alive():  # the run died while this worker was busy: its other entries are not started
        os._exit(128 + signal.SIGTERM)
    _STATE["active"], _STATE["interrupted"] = True, False
    try:
        os.chdir(cwd)
        with redirect_stdout(out), redirect_stderr(err):
            try:
                cli.main(args=[command, *argv], prog_name="bakekit")
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        code = 130
    finally:
        _STATE["active"] = False
        os.chdir(previous)
        cli._invoked = invoked
    return code, out.getvalue(), err.getvalue()


def _library_modules(commands: list[str]) -> list[str]:
    """The ``bakekit.*`` modules each command's function imports lazily (read off its code object), so
    the forkserver imports them once and every worker starts with them."""
    from .main import cli

    names = []
    for name in commands:
        try:
            cmd = cli.get_command(None, name)
        except Exception:  # noqa: BLE001 - the entry itself reports a broken command
            continue
        fn = getattr(cmd, "callback", None)
        fn = getattr(fn, "__wrapped__", fn)
        code = getattr(fn, "__code__", None)
        names.append(f"bakekit_cli.{name}")
        if code is not None:
            names.extend(n for n in code.co_names if n.startswith("bakekit.") and n not in names)
    return names


def _pool_factory(commands: list[str]):
    def make(workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # fork is the fastest start and safe while this process has not used OpenImageIO (whose thread
        # pool could hold a lock at the fork; numpy's BLAS threads are fork-aware). Otherwise (a test
        # runner that baked in-process, say) workers fork from a forkserver that imported bakekit, numpy
        # and OpenImageIO once.
        if "OpenImageIO" not in sys.modules and "fork" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("fork")
        else:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["bakekit_cli.main", "bakekit_cli.run", "bakekit.io.images", "numpy",
                                        "OpenImageIO", *_library_modules(commands)])
        return ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                                   initargs=(commands, os.getpid()))

    return make


# ---------------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------------
@click.command(cls=BakeCommand, epilog=EPILOG, short_help="Run several bakes from a TOML recipe, in parallel.")
@click.argument("recipe", type=click.Path())
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=None,
              help="Entries run at the same time, each in its own worker process [default: the CPU count].")
@click.option("--cluster", "cluster", default=None, metavar="ADDRESS",
              help="Run the entries as tasks on a Dask cluster: a scheduler address tcp://HOST:PORT, or local[:N] "
                   "for a LocalCluster of N worker processes started for this run.")
@click.option("--cluster-timeout", type=click.FloatRange(min=0.1), default=10.0, show_default=True, metavar="SECONDS",
              help="With --cluster: how long to wait for the scheduler.")
@click.option("--ship", is_flag=True,
              help="With --cluster: send each entry's input bytes with its task and write the returned outputs "
                   "here (for workers without the shared filesystem).")
@report_options
def command(recipe, jobs, cluster, cluster_timeout, ship, report):  # noqa: C901 - one flow: plan, run, report
    """Run the [[bake]] entries of RECIPE: each names a command and gives its options as keys.

    \b
      [[bake]]
      name = "rock"                # optional
      command = "normal"
      input = "rock-height.png"    # the positional argument (its name or "input")
      output = "out/rock-normal.png"
      strength = 4
      y-down = true

    Paths are relative to the recipe's folder. Everything is checked before anything runs (unknown
    command or key, wrong type, missing key, two entries writing one file); an entry that reads
    another's output runs after it (a cycle is refused). The outputs are the same bytes whatever --jobs.
    One failing entry does not stop the others (those reading its outputs are skipped); run then exits 1
    naming it.
    """
    from bakekit.recipe import load_recipe, plan_entries, run_entries
    from .main import COMMANDS

    commands = [c for c in COMMANDS if c not in NOT_IN_RECIPES and command_spec(c) is not None]
    recipe_bytes = _read_or_none(recipe)  # the plan is kept under these bytes (bakekit_cli.rerun)
    tables = load_recipe(recipe)
    if cluster is not None and (cluster.strip() == "local" or cluster.strip().startswith("local:")):
        _prestart_local_cluster(tables)
    entries = plan_entries(recipe, tables, command_spec, commands)
    _check_up_front(recipe, entries, tables)
    from .options import applies_only

    applies_only("--ship", not ship or cluster is not None, "with --cluster")
    applies_only("--cluster-timeout", cluster is not None or not _given("cluster_timeout"), "with --cluster")
    _pass_max_pixels(entries, tables, report.max_pixels)
    argv_before_cache = {e.index: list(e.argv) for e in entries}  # the plan's words (rerun.store_plan)
    if report.cache_dir is not None and not ship:  # --ship: the client's cache, looked up before sending
        for e in entries:
            if "cache" in command_spec(e.command).params:
                e.argv += ["--cache", os.path.abspath(report.cache_dir)]
    pool_factory = _pool_factory(sorted({e.command for e in entries}))
    execute = execute_entry
    client_cache = None
    if report.cache_dir is not None and cluster is None:
        # hits are restored here, before any worker starts (a recipe of hits starts none)
        from .cache import ClientCache

        client_cache = ClientCache(report.cache_dir, stable=_stable_inputs(recipe, entries), newer_than=(recipe,))
        pool_factory = _cache_first(pool_factory, client_cache)
        execute = functools.partial(_cached_execute, client_cache)
    cluster_pool = None
    if cluster is not None:
        started = time.perf_counter()
        cluster_pool = _cluster_pool(cluster, cluster_timeout, ship, entries, recipe)
        cluster_start = time.perf_counter() - started  # connect (a LocalCluster: start it) and probe
        pool_factory = lambda workers: cluster_pool  # noqa: E731
        jobs = jobs or max(2, len(entries))
    jobs = jobs or available_cpus()
    base = os.path.dirname(os.path.abspath(recipe))
    summary = RunSummary("run")
    summary.add_input(recipe)
    summary.choices.update({"jobs": jobs, "entries": len(entries), "order": [e.index for e in entries]})
    if cluster is not None:
        summary.choices.update({"cluster": cluster, "files": "ship" if ship else "shared"})
    done = [0, 0]  # entries finished, of which restored from the cache

    def on_result(entry, res):
        done[0] += 1
        done[1] += '"cache": "hit"' in res.stdout
        cached = f", {done[1]} cached" if report.cache_dir is not None else ""
        report.progress(done[0] / len(entries), f"{done[0]}/{len(entries)} entries{cached}")
        for line in res.stderr.splitlines():
            if line.strip() and (res.exit_code == 0 or report.verbose):
                report.warn(f"{entry.label}: {line}") if ": warning: " in line else report.info(f"{entry.label}: {line}")
        if res.exit_code == 0:
            report.info(f"{entry.label}: done in {res.seconds:.2f} s")

    t0 = time.perf_counter()
    try:
        results = run_entries(entries, base, execute, jobs=jobs, pool_factory=pool_factory,
                              on_result=on_result, always_pool=cluster_pool is not None)
    except KeyboardInterrupt as exc:
        results = getattr(exc, "results", [])
        ok = [r.index for r in results if r.exit_code == 0]
        report.end_progress()
        code = getattr(exc, "exit_code", None) or (128 + exc.signum if getattr(exc, "signum", None) else 130)
        by = "" if code == 130 else f" by {signal.Signals(code - 128).name}"
        click.echo(f"{report.command_path}: error: interrupted{by}; {len(ok)} of {len(entries)} entries had finished "
                   f"(their outputs are complete), the others wrote nothing", err=True)
        click.get_current_context().exit(code)
    summary.timings["total"] = round(time.perf_counter() - t0, 6)
    for kept in (client_cache, getattr(cluster_pool, "client_cache", None)):
        if kept is not None:
            kept.save_memo()  # the hashes of this run's files, for the next (bakekit.io.cache.DigestMemo)
    if cluster_pool is not None:  # the cluster's own costs, apart: its start before, its close within total
        summary.timings["cluster_start"] = round(cluster_start, 6)
        summary.timings["cluster_close"] = round(cluster_pool.close_seconds, 6)
    by_index = {e.index: e for e in entries}
    produced = {os.path.realpath(os.path.join(base, o)) for x in entries for o in x.outputs}  # once, not per input
    details = []
    for res in results:
        e = by_index[res.index]
        entry_summary = _parse_json(res.stdout)
        detail = {"index": e.index, "name": e.name, "command": e.command, "argv": e.argv,
                  "exit_code": res.exit_code, "seconds": res.seconds}
        if cluster_pool is not None and (e.command, tuple(e.argv)) in cluster_pool.details:
            detail.update(cluster_pool.details[(e.command, tuple(e.argv))])
        if res.skipped_because is not None:
            detail["skipped_because"] = by_index[res.skipped_because].label
        if entry_summary is not None:
            detail["summary"] = entry_summary
            if entry_summary.get("cache") is not None:
                detail["cache"] = entry_summary["cache"]
            for out in entry_summary.get("outputs", []):
                summary.outputs.append({**out, "path": _rel(base, out["path"])})
            for path in entry_summary.get("inputs", []):
                if os.path.realpath(os.path.join(base, path)) not in produced:
                    summary.add_input(_rel(base, path))
        elif res.exit_code == 0:
            for out in e.outputs:
                summary.outputs.append({"path": _rel(base, out)})
        if res.exit_code not in (0, -1):
            detail["error"] = _last_error(res.stderr)
        details.append(detail)
    summary.entries = details
    if cluster_pool is not None and not ship and report.cache_dir is not None:
        _touch_restored(recipe, base, [by_index[d["index"]] for d in details if d.get("cache") == "hit"])
    failed = [r for r in results if r.exit_code not in (0, -1)]
    skipped = [r for r in results if r.exit_code == -1]
    summary.stats["failed"] = len(failed)
    summary.stats["skipped"] = len(skipped)
    if report.cache_dir is not None:
        summary.stats["cache_hits"] = sum(1 for d in details if d.get("cache") == "hit")
        summary.stats["cache_misses"] = sum(1 for d in details if d["exit_code"] != -1 and d.get("cache") != "hit")
    if client_cache is not None and not failed and not skipped and not _given("max_pixels"):
        _keep_plan(client_cache, recipe, recipe_bytes, entries, argv_before_cache)
    report.finish(summary)
    if failed:
        names = ", ".join(by_index[r.index].label for r in failed)
        tail = f"; {len(skipped)} entr{'ies' if len(skipped) != 1 else 'y'} reading its outputs skipped" if skipped else ""
        finished = len(results) - len(failed) - len(skipped)
        click.echo(f"{report.command_path}: error: {names} failed: {_last_error(failed[0].stderr) or 'exit ' + str(failed[0].exit_code)}"
                   f"{tail}; {finished} of {len(entries)} entries finished", err=True)
        # every failure a usage error (a bad option value an entry's command refused): the recipe is wrong
        click.get_current_context().exit(2 if all(r.exit_code == 2 for r in failed) else 1)


def _check_up_front(recipe, entries, tables) -> None:
    """What run can check before anything runs, beyond the values themselves (:class:`OptionError`, exit 2):
    every output's folder exists (or is a folder another entry writes), and an encoding's format, depth
    and ``signed`` go together (``signed = true`` needs a float EXR or TIFF, not a PNG or a Radiance HDR)."""
    from bakekit.encode import check_signed_storage
    from bakekit.errors import OptionError
    from bakekit.io.images import resolve_output_format

    written = {k for e in entries for k in e.output_keys}
    problems = []
    for e in entries:
        for out, key in zip(e.outputs, e.output_keys):
            folder = os.path.dirname(key)
            if not os.path.isdir(folder) and folder not in written:
                problems.append(f"{e.label}: output {out!r}: folder {os.path.dirname(out) or '.'!r} does not exist")
        spec = command_spec(e.command)
        if "signed" not in spec.params or "output" not in spec.params:
            continue
        values = {spec.key_to_param(k): v for k, v in tables[e.index - 1].items() if k not in ("command", "name")}
        out = values.get("output")
        if not isinstance(out, str):
            continue
        depth = values.get("depth")
        compression = values.get("compression")
        try:
            fmt, depth, _ = resolve_output_format(out, None if depth is None else str(depth),
                                                  None if compression is None else str(compression))
        except OptionError as exc:
            problems.append(f"{e.label}: {_as_keys(exc)}")
            continue
        if values.get("signed") is True:
            try:
                check_signed_storage(fmt, depth)
            except OptionError as exc:
                problems.append(f"{e.label}: {_as_keys(exc)} ({out})")
    if problems:
        more = f" (and {len(problems) - 1} more problem{'s' if len(problems) > 2 else ''})" if len(problems) > 1 else ""
        raise OptionError(f"{recipe}: {problems[0]}{more}")


def _as_keys(exc) -> str:
    """An OptionError's message with the parameters it names spelled as recipe keys (``key 'depth'``)."""
    name = lambda n: n if n.startswith("-") or not n[:1].islower() else f"key '{n.replace('_', '-')}'"  # noqa: E731
    return exc.render(name) if hasattr(exc, "render") else str(exc)


def _prestart_local_cluster(tables) -> None:
    """``--cluster local[:N]``: start the process its workers fork from now, importing the recipe's bake
    modules there while this process validates the recipe (:func:`bakekit_cli.cluster.prestart_local_workers`).
    Without Dask nothing starts (the cluster step says how to install it)."""
    import importlib.util

    if importlib.util.find_spec("distributed") is None:
        return
    from .cluster import prestart_local_workers
    from .main import COMMANDS

    names = sorted({t.get("command") for t in tables if t.get("command") in COMMANDS and t.get("command") not in
                    NOT_IN_RECIPES})
    prestart_local_workers(_library_modules(names))


def _touch_restored(recipe: str, base: str, entries) -> None:
    """On a cluster's shared filesystem the workers restore the hits (their commands' own ``--cache``),
    knowing nothing of the recipe: an output a worker left in place that is older than the recipe has its
    time set to now here, as this process's own restores do (:meth:`bakekit.io.cache.BakeCache.restore`),
    so that make, reading run's depfile, sees it up to date."""
    try:
        newest = os.stat(recipe).st_mtime_ns
    except OSError:
        return
    for e in entries:
        for out in e.outputs:
            path = os.path.join(base, out)
            try:
                if os.path.isfile(path) and not os.path.islink(path) and os.stat(path).st_mtime_ns < newest:
                    os.utime(path)
            except OSError:
                pass


def _read_or_none(path: str) -> bytes | None:
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError:
        return None


def _stable_inputs(recipe: str, entries) -> set[str]:
    """The entries' inputs (normalised absolute paths) that no entry writes: their hashes are read once
    per run, however many entries name them."""
    base = os.path.dirname(os.path.abspath(recipe))
    written = {k for e in entries for k in e.output_keys}
    stable = set()
    for e in entries:
        for path in e.inputs:
            full = os.path.normpath(os.path.join(base, path))
            real = os.path.realpath(full)
            if not any(real == k or real.startswith(k + os.sep) for k in written):
                stable.add(full)
    return stable


def _keep_plan(client_cache, recipe: str, recipe_bytes, entries, argv_before_cache: dict) -> None:
    """After a run in which every entry succeeded, keep the recipe's plan in the cache so that an unchanged
    re-run restores it without planning (:mod:`bakekit_cli.rerun`). Only if the recipe did not change while
    it ran and every entry was looked up; a plan that cannot be written is no loss."""
    from .rerun import store_plan

    keys = {e.index: client_cache.keys.get((e.command, tuple(e.argv))) for e in entries}
    if recipe_bytes is None or None in keys.values() or _read_or_none(recipe) != recipe_bytes:
        return
    cache_option = {e.index: e.argv[len(argv_before_cache[e.index]):] != [] for e in entries}
    try:
        store_plan(client_cache.cache, recipe_bytes, os.path.dirname(os.path.abspath(recipe)), entries, argv_before_cache,
                   cache_option, keys)
    except OSError:
        pass


def _cached_execute(client_cache, command: str, argv: list[str], cwd: str):
    """``execute_entry`` after a look in the cache (``--jobs 1``: both in this process)."""
    return client_cache.lookup(command, argv, cwd) or execute_entry(command, argv, cwd)


def _cache_first(pool_factory, client_cache):
    """A pool factory whose pools restore cache hits here and start their worker processes only for the
    first miss."""
    from concurrent.futures import Future

    class CacheFirstPool:
        def __init__(self, workers):
            self.workers, self.pool = workers, None

        def submit(self, fn, command, argv, cwd):
            restored = client_cache.lookup(command, argv, cwd)
            if restored is not None:
                done = Future()
                done.set_result(restored)
                return done
            if self.pool is None:
                self.pool = pool_factory(self.workers)
            return self.pool.submit(execute_entry, command, argv, cwd)

        def interrupt(self):
            if self.pool is not None:
                from bakekit.recipe import _interrupt_workers

                _interrupt_workers(self.pool)

        def shutdown(self, wait=True, cancel_futures=False):
            if self.pool is not None:
                self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)

    return CacheFirstPool


def _given(name: str) -> bool:
    source = click.get_current_context().get_parameter_source(name)
    return source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP")


def _cluster_pool(address_text: str, timeout: float, ship: bool, entries, recipe: str):
    """Connect to (or start) the cluster and, on a shared filesystem, probe that every worker sees the
    recipe's paths. Usage problems raise OptionError (exit 2); an unreachable scheduler a BakeError."""
    from bakekit.errors import BakeError, OptionError
    from bakekit.io.paths import write_bytes_atomic

    from . import cluster as cl

    try:
        address = cl.ClusterAddress.parse(address_text)
    except ValueError as exc:
        raise OptionError(str(exc), "--cluster") from None
    if ship:  # a shipped entry bakes in a private folder on the worker: its paths must stay inside it
        for e in entries:
            for path in [*e.inputs, *e.outputs]:
                if not os.path.exists(os.path.join(os.path.dirname(os.path.abspath(recipe)), path)) \
                        and path in e.inputs and "/" not in path and "." not in path:
                    continue  # a built-in name (teapot), not a file
                norm = os.path.normpath(path)
                if os.path.isabs(path) or norm == ".." or norm.startswith("../"):
                    raise OptionError(f"{e.label}: {path}: with --ship every path must lie inside the recipe's "
                                      "folder (no absolute path, no '..')", "--ship")
    try:
        client, local = cl.connect(address, timeout)
    except cl.ClusterUnavailable as exc:
        raise OptionError(str(exc), "--cluster") from None
    except ConnectionError as exc:
        raise BakeError(str(exc)) from None
    base = os.path.dirname(os.path.abspath(recipe))

    def write_output(cwd, produced, declared):
        """One entry's shipped outputs as one set, published now (not with run's own set at its end); a
        folder it writes (a cube map's faces) is staged and swapped in whole, as the entry would have."""
        from bakekit.io.publish import OutputSet

        with OutputSet() as outputs:
            for out in declared:
                inside = [rel for rel in produced if rel.startswith(os.path.normpath(out) + os.sep)]
                if inside:  # replaced only if it is a previous output of the same kind (its manifest)
                    names = {os.path.basename(rel) for rel in inside}
                    marker = next((m for m in ("cubemap.json", "ibl.json") if m in names), None)
                    outputs.folder(os.path.join(cwd, out), marker=marker)
            for rel, data in produced.items():
                write_bytes_atomic(os.path.join(cwd, rel), data)

    client_cache = None
    if ship and click.get_current_context().params.get("cache") is not None:
        from .cache import ClientCache

        client_cache = ClientCache(click.get_current_context().params["cache"], newer_than=(recipe,))
    pool = cl.ClusterPool(client, local, ship=ship, write_output=write_output, client_cache=client_cache,
                          entries_by_argv={(e.command, tuple(e.argv)): (e.inputs, e.outputs) for e in entries})
    if not ship:
        written = {os.path.normpath(os.path.join(base, o)) for e in entries for o in e.outputs}
        inputs = sorted({os.path.normpath(os.path.join(base, i)) for e in entries for i in e.inputs} - written)
        inputs = [i for i in inputs if os.path.exists(i)]  # built-in names (teapot) are not paths
        folders = sorted({os.path.dirname(o) or base for o in written})
        problems = pool.probe(inputs, folders)
        if problems:
            pool.shutdown()
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise BakeError(f"{problems[0]}{more}: on a cluster every path must resolve the same on every "
                            "worker; use --ship for workers without the shared filesystem")
    return pool


def _pass_max_pixels(entries, tables, max_pixels) -> None:
    """``bakekit run --max-pixels N`` applies to every entry that does not set its own."""
    from bakekit.io.images import DEFAULT_MAX_PIXELS

    if max_pixels is None or max_pixels == DEFAULT_MAX_PIXELS:
        return
    for e in entries:
        spec = command_spec(e.command)
        own = any(spec.key_to_param(k) == "max_pixels" for k in tables[e.index - 1])
        if "max_pixels" in spec.params and not own:
            e.argv += ["--max-pixels", str(max_pixels)]


def RunSummary(command: str):  # noqa: N802 - a class made on first use, so --help stays light
    """A :class:`BakeSummary` that also carries each entry's result (``entries``, in ``--json`` only)."""
    from bakekit.summary import BakeSummary

    class _RunSummary(BakeSummary):
        entries: list

        def to_dict(self) -> dict:
            d = super().to_dict()
            d["entries"] = getattr(self, "entries", [])
            return d

    return _RunSummary(command)


def _parse_json(text: str):
    text = text.strip()
    if not text.startswith("{"):
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return None


def _last_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if ": error: " in ln or ": FAIL: " in ln:
            return ln.split(": error: ", 1)[-1] if ": error: " in ln else ln.split(": ", 1)[-1]
    return lines[-1] if lines else ""


