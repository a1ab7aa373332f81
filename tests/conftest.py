"""Shared fixtures: a CLI runner, temporary folders, and real OpenGL through Mesa's EGL.

Tests marked ``gl`` take the ``gl_context`` fixture. Without EGL they skip, unless
``BAKEKIT_REQUIRE_GL=1`` (as ``.ci/run`` sets), when the missing context is a failure.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import settings

# CI (CI=true) draws the same examples every run, so a failure there reproduces here.
settings.register_profile("ci", derandomize=True, database=None, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def runner():
    return CliRunner()


@pytest.fixture
def invoke(runner):
    """``invoke(args...) -> Result`` through the real ``bakekit`` group, with stderr kept apart."""
    from bakekit_cli.main import cli

    def _invoke(*args, **kwargs):
        return runner.invoke(cli, [str(a) for a in args], catch_exceptions=False, **kwargs)

    return _invoke


def assert_one_line_error(result, code: int, *fragments: str):
    """The CLI failed with ``code``, one line on stderr containing every fragment, no traceback."""
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    err = result.stderr.strip()
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout
    assert len(err.splitlines()) == 1, err
    assert ": error: " in err, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)


_GL = {}


@pytest.fixture(scope="session")
def gl_context():
    """A moderngl standalone context on EGL (Mesa llvmpipe), shared by the session."""
    if "ctx" not in _GL:
        try:
            import moderngl

            _GL["ctx"] = moderngl.create_context(standalone=True, backend="egl", require=330)
        except Exception as exc:  # noqa: BLE001 - any failure to get a context means "no GL here"
            _GL["ctx"] = None
            _GL["why"] = f"{type(exc).__name__}: {exc}"
    if _GL["ctx"] is None:
        if os.environ.get("BAKEKIT_REQUIRE_GL") == "1":
            pytest.fail(f"BAKEKIT_REQUIRE_GL=1 but no OpenGL context: {_GL['why']}")
        pytest.skip(f"no OpenGL through EGL: {_GL['why']}")
    return _GL["ctx"]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
