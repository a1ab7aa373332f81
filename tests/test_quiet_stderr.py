"""Silencing C libraries' stderr during reads is process-wide: concurrent readers must restore it."""
from __future__ import annotations

import os
import threading

from bakekit.io.images import _quiet_stderr


def test_concurrent_quiet_blocks_restore_stderr():
    """compare reads two files at once; the two redirections of file descriptor 2 must not leave it on
    /dev/null (every later error message of the command was lost, about one run in ten)."""
    before = os.fstat(2)
    barrier = threading.Barrier(4)

    def read():
        for _ in range(200):
            with _quiet_stderr():
                barrier.wait(timeout=5) if _ % 50 == 0 else None
                assert os.fstat(2).st_rdev == os.stat(os.devnull).st_rdev  # silenced inside

    threads = [threading.Thread(target=read) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino, after.st_rdev) == (before.st_dev, before.st_ino, before.st_rdev)
