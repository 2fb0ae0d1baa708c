"""Shared by the benchmark tests: background threads that keep the cores busy."""

from __future__ import annotations

import contextlib
import hashlib
import os
import threading

import pytest


@contextlib.contextmanager
def _busy_cores(threads: int | None = None):
    """Keep cores busy for the duration: one background thread per core by default, so that the
    test's own computation competes for a core (hashing releases the GIL: the CPU is taken, not
    the interpreter)."""
    stop = threading.Event()
    block = b"\x5a" * (4 << 20)

    def burn() -> None:
        while not stop.is_set():
            hashlib.sha256(block).digest()

    workers = [threading.Thread(target=burn, daemon=True) for _ in range(threads or os.cpu_count() or 1)]
    for worker in workers:
        worker.start()
    try:
        yield
    finally:
        stop.set()
        for worker in workers:
            worker.join()


@pytest.fixture
def busy_cores():
    """``with busy_cores(): ...`` runs the block on a busy machine (see :func:`_busy_cores`)."""
    return _busy_cores
