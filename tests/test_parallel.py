"""The one row-block pool: results in block order and independent of the thread count; a failing block or
an interrupt stops the work promptly (blocks not yet started are dropped) and the exception reaches the
caller; the users of the pool (PNG encoder, resampling, bump, height, tangents) give the same bytes on 1 or
several threads."""
from __future__ import annotations

import signal
import threading
import time

import numpy as np
import pytest

from bakekit import parallel
from bakekit.parallel import imap_blocks, map_blocks, row_blocks


def test_row_blocks_cover_the_rows_once():
    assert row_blocks(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert row_blocks(0, 4) == []
    with pytest.raises(ValueError, match="block_rows"):
        row_blocks(10, 0)


@pytest.mark.parametrize("threads", [1, 2, 3, 8])
def test_results_come_back_in_block_order(threads):
    def fn(r0, r1):
        time.sleep(0.002 * ((r0 * 7) % 5))  # finish out of order
        return list(range(r0, r1))

    out = map_blocks(fn, 103, 10, threads=threads)
    assert [x for block in out for x in block] == list(range(103))


def test_the_pool_is_capped_by_the_blocks_and_the_cpus(monkeypatch):
    monkeypatch.setattr(parallel, "available_cpus", lambda: 3)
    assert parallel.pool_size(100) == 3
    assert parallel.pool_size(2) == 2
    assert parallel.pool_size(0) == 1
    assert parallel.pool_size(100, threads=5) == 5
    seen = set()
    map_blocks(lambda a, b: seen.add(threading.current_thread().name) or time.sleep(0.01), 40, 1)
    assert 1 <= len(seen) <= 3


def test_progress_reaches_one_in_order():
    seen = []
    map_blocks(lambda a, b: None, 50, 7, threads=2, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) == 8


def test_a_failing_block_stops_the_rest_and_raises_its_error():
    started = []

    def fn(r0, r1):
        started.append(r0)
        if r0 == 3:
            raise ValueError("block 3 failed")
        time.sleep(0.02)

    with pytest.raises(ValueError, match="block 3 failed"):
        map_blocks(fn, 200, 1, threads=2)
    assert len(started) < 20  # of 200: the queued blocks were dropped (counted, not timed: the machine is shared)


def test_a_failure_in_a_later_block_is_not_masked_as_a_cancellation():
    def fn(r0, r1):
        if r0 == 1:
            raise KeyError("late")
        time.sleep(0.05 if r0 == 0 else 0.0)

    with pytest.raises(KeyError, match="late"):
        map_blocks(fn, 50, 1, threads=2)


def test_an_interrupt_returns_promptly_and_drops_the_queued_blocks():
    """Ctrl-C while the caller waits: KeyboardInterrupt reaches it at once, nothing keeps running after."""
    done = []
    main = threading.main_thread().ident

    def fn(r0, r1):
        if r0 == 4:  # Ctrl-C arrives while the caller waits, a few blocks in (the same point on any machine)
            signal.pthread_kill(main, signal.SIGINT)
        time.sleep(0.05)
        done.append(r0)

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            map_blocks(fn, 400, 1, threads=2)  # 10 s of work
    finally:
        signal.signal(signal.SIGINT, previous)
    count = len(done)
    time.sleep(0.2)
    assert count < 20 and len(done) == count  # the queued blocks were dropped; none ran after the call returned


def test_an_abandoned_iterator_drops_its_blocks():
    done = []

    def fn(r0, r1):
        time.sleep(0.01)
        done.append(r0)
        return r0

    it = imap_blocks(fn, 300, 1, threads=2)
    assert next(it) == 0
    it.close()
    count = len(done)
    time.sleep(0.05)
    assert count < 20 and len(done) == count


# ---------------------------------------------------------------------------------------------------
# The users of the pool: the same bytes on any number of threads
# ---------------------------------------------------------------------------------------------------


def test_png_bytes_do_not_depend_on_the_thread_count(rng):
    from bakekit.io.png import encode_png

    img = (rng.random((700, 300, 3)) * 40).astype(np.uint8)  # several blocks
    one = encode_png(img, threads=1)
    for threads in (2, 3, 7):
        assert encode_png(img, threads=threads) == one


@pytest.mark.parametrize("filter", ["bilinear", "bicubic", "area"])
def test_resampling_does_not_depend_on_the_thread_count(rng, filter):
    from bakekit import cubemap as cm

    env = cm.Environment("latlong", rng.random((64, 128, 3)).astype(np.float32))
    one = cm.environment_to_faces(env, 24, filter, threads=1)
    np.testing.assert_array_equal(cm.environment_to_faces(env, 24, filter, threads=3), one)
    # and the serial per-face path the face writer uses gives the same values
    face = cm._resample(env, lambda rows, off: cm._face_grid(2, 24, rows, off), 24, 2.0 / 24, filter)
    np.testing.assert_array_equal(face, one[2])


def test_bump_and_height_do_not_depend_on_the_thread_count(rng):
    from bakekit import bump, height
    from bakekit.surfaces import make_surface

    surface = make_surface("torus")
    a = bump.bake_bump_arrays(surface, "0.01*sin(8*pi*u)*sin(4*pi*v)", 64, 200, threads=1)
    b = bump.bake_bump_arrays(surface, "0.01*sin(8*pi*u)*sin(4*pi*v)", 64, 200, threads=3)
    np.testing.assert_array_equal(a.normals, b.normals)
    assert a.stats == b.stats
    h = rng.random((300, 50)).astype(np.float32)
    outs = []
    for threads in (1, 3):
        out = np.zeros((300, 50), dtype=np.float32)
        height._run_row_blocks(300, lambda r0, r1: out.__setitem__(slice(r0, r1), np.sqrt(h[r0:r1])),
                               threads=threads, block_rows=16)
        outs.append(out)
    np.testing.assert_array_equal(*outs)


def test_pool_threads_leave_interrupts_to_the_main_thread():
    """A signal sent to the process must reach the main thread (where Python acts on it): pool threads
    block SIGINT, SIGTERM and SIGHUP; the caller's own mask is untouched."""
    import signal

    from bakekit.parallel import map_blocks

    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    masks = map_blocks(lambda i: signal.pthread_sigmask(signal.SIG_BLOCK, []), [(i,) for i in range(4)], threads=2)
    for mask in masks:
        assert {signal.SIGINT, signal.SIGTERM, signal.SIGHUP} <= set(mask)
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before
    assert signal.SIGINT not in before
