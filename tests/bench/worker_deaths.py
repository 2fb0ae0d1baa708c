"""Tasks that kill their worker process, for the runner's retry tests on the pool and on Ray (module level: pickled)."""

import os
from pathlib import Path


def die(code):
    os._exit(code)


def die_once(flag):
    """Kill the worker the first time (no flag file yet), return the flag's path the second."""
    if not Path(flag).exists():
        Path(flag).write_text("died once")
        os._exit(9)
    return flag


def dispatch(what, value):
    return {"die": die, "die_once": die_once, "square": lambda v: v * v}[what](value)


def tasks(flag):
    """A task that always dies, one that dies once, two that do not: results ``[error, 16, flag, 25]``."""
    return [("die", 3), ("square", 4), ("die_once", str(flag)), ("square", 5)]
