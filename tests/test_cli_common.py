"""Rules every command shares: options that cannot apply are refused, not silently ignored."""
import json
import os
import subprocess
import sys

import pytest

from conftest import assert_one_line_error


@pytest.mark.parametrize("args,option", [
    (["lightvec", "plane", "--light", "1,2,3", "-o", "{d}/l.glb", "--size", "64"], "--size"),
    (["lightvec", "{d}/none.ply", "--light", "1,2,3", "-o", "{d}/l.glb", "--tessellation", "8"], "--tessellation"),
    (["preview", "torus", "--directional", "-o", "{d}/p.png", "--size", "16"], "--directional"),
    (["preview", "torus", "--reflect", "vertex", "-o", "{d}/p.png", "--size", "16"], "--reflect"),
    (["preview", "torus", "--envmap-space", "eye", "-o", "{d}/p.png", "--size", "16"], "--envmap-space"),
    (["cubemap", "{d}/sky.exr", "-o", "{d}/faces", "--samples", "4"], "--samples"),
    (["cubemap", "{d}/sky.exr", "-o", "{d}/faces", "--at", "0,0,0"], "--at"),
    (["cubemap", "{d}/sky.exr", "--to", "hcross", "-o", "{d}/c.png", "--names", "px"], "--names"),
    (["mesh", "{d}/h.ply", "{d}/l.ply", "-o", "{d}/m.png", "--space", "object", "--bitangent", "per-vertex"],
     "--bitangent"),
    (["bump", "--surface", "torus", "--bump", "0", "-o", "{d}/b.png", "--tessellation", "8x8"], "--tessellation"),
])
def test_options_that_do_not_apply_are_usage_errors(invoke, tmp_path, args, option):
    args = [a.replace("{d}", str(tmp_path)) for a in args]
    assert_one_line_error(invoke(*args), 2, option, "applies only")
    assert list(tmp_path.iterdir()) == []


def test_an_option_left_at_its_default_is_not_refused_but_naming_it_is(invoke, tmp_path):
    # --reflect pixel is the default: refused without --envmap because it was given, whatever its value
    base = ("preview", "torus", "-o", tmp_path / "p.png", "--size", "8", "--light", "1,2,3")
    result = invoke(*base)
    assert result.exit_code == 0, result.stderr
    (tmp_path / "p.png").unlink()
    assert_one_line_error(invoke(*base, "--reflect", "pixel"), 2, "--reflect", "applies only")
    assert list(tmp_path.iterdir()) == []


CONSOLE_PROBE = """import atexit, os, pathlib, sys
end = os._exit
os._exit = lambda code: (pathlib.Path("fast").write_text(str(code)), end(code))
atexit.register(lambda: pathlib.Path("handled").write_text("yes"))
from bakekit_cli.main import main
sys.exit(main())
"""


@pytest.mark.parametrize("words, code", [(["preview", "torus", "--size", "8", "--light", "1,2,3", "-o", "p.png",
                                           "--json"], 0),
                                          (["preview", "torus", "--size", "0", "-o", "p.png"], 2)])
def test_the_console_script_ends_without_the_teardown_after_its_handlers(tmp_path, words, code):
    """The console script's process (its file is named ``bakekit``) ends through ``os._exit`` once its output
    is flushed and its exit handlers have run, with the command's exit code; its --json arrives whole."""
    script = tmp_path / "bakekit"
    script.write_text(CONSOLE_PROBE)
    proc = subprocess.run([sys.executable, str(script), *words], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == code, proc.stderr
    assert (tmp_path / "fast").read_text() == str(code)
    assert (tmp_path / "handled").read_text() == "yes"
    if code == 0:
        assert json.loads(proc.stdout)["command"] == "preview" and (tmp_path / "p.png").is_file()
    else:
        assert proc.stderr.count("\n") == 1 and "error" in proc.stderr


def test_main_called_in_a_process_of_its_own_exits_as_always(tmp_path, monkeypatch):
    """:func:`bakekit_cli.main.main` called by another program (here pytest) raises SystemExit, never
    ``os._exit``: the caller goes on."""
    from bakekit_cli import main as console

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["bakekit", "preview", "torus", "--size", "8", "--light", "1,2,3", "-o", "p.png"])
    monkeypatch.setattr(os, "_exit", lambda code: pytest.fail("os._exit called in the caller's process"))
    with pytest.raises(SystemExit) as info:
        console.main()
    assert info.value.code in (0, None) and (tmp_path / "p.png").is_file()


@pytest.mark.parametrize("closed", ["stdout", "stderr"])
def test_the_console_script_with_a_stream_closed_at_start_exits_as_always(tmp_path, closed):
    """A stream closed before the command starts (``1>&-``: Python makes it None) is no reason for a
    traceback: the command writes its output and exits 0 through the ordinary exit."""
    import os as _os

    script = tmp_path / "bakekit"
    script.write_text("from bakekit_cli.main import main\nmain()\n")
    fd = {"stdout": 1, "stderr": 2}[closed]

    def close_it():
        _os.close(fd)

    proc = subprocess.run([sys.executable, str(script), "preview", "torus", "--size", "8", "--light", "1,2,3",
                           "-o", "p.png"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          preexec_fn=close_it)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "p.png").is_file() and "Traceback" not in proc.stderr + proc.stdout


def test_python_m_bakekit_cli_ends_like_the_console_script(tmp_path):
    """``python -m bakekit_cli`` is the console script too: the same fast end, its handlers run first."""
    probe = tmp_path / "sitecustomize.py"  # loaded at start: registers a handler and records the os._exit
    probe.write_text("import atexit, os, pathlib\nend = os._exit\n"
                     "os._exit = lambda code: (pathlib.Path('fast').write_text(str(code)), end(code))\n"
                     "atexit.register(lambda: pathlib.Path('handled').write_text('yes'))\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, "-m", "bakekit_cli", "preview", "torus", "--size", "8", "--light",
                           "1,2,3", "-o", "p.png"], cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "fast").read_text() == "0" and (tmp_path / "handled").read_text() == "yes"


def test_a_ctrl_c_in_the_final_flush_still_interrupts(monkeypatch):
    """The fast end's flush lets a KeyboardInterrupt through (it is not a flush failure to hide)."""
    from bakekit_cli import main as console

    class Blocked:
        def flush(self):
            raise KeyboardInterrupt

    monkeypatch.setattr(sys, "stdout", Blocked())
    with pytest.raises(KeyboardInterrupt):
        console._exit_now(0)
