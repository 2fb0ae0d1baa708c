"""Where independent tasks run: the built-in process pool, a local Ray, or a Ray cluster.

``--executor`` on every ``cdsp bench`` suite, ``cdsp library fit`` and ``cdsp tune`` takes

- ``pool`` (default): ``--jobs`` spawned worker processes on this machine
  (:mod:`cdsp.bench.runner`);
- ``ray``: a Ray instance started on this machine for the run with ``--jobs`` CPUs, shut down
  after it (:mod:`cdsp.bench.ray_tasks`);
- ``ray://HOST:PORT`` (Ray Client) or ``HOST:PORT`` / ``auto`` (a node of the cluster): an
  existing Ray cluster, whose CPUs decide how many tasks run at once (``--jobs`` is not used).

Tasks are independent and single-threaded wherever they run, so their results do not depend on
the executor (docs/scale.md).
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass

from cdsp.exceptions import ParameterError

#: ``HOST:PORT`` of a Ray node (an IPv4 address or a host name).
_ADDRESS = re.compile(r"[A-Za-z0-9][A-Za-z0-9.-]*:[0-9]{1,5}")


@dataclass(frozen=True)
class Executor:
    """Where a run's tasks execute.

    Attributes:
        kind: ``"pool"`` or ``"ray"``.
        address: For Ray: None to start a local instance, else what ``ray.init(address=...)``
            takes (``"ray://host:10001"``, ``"host:6379"``, ``"auto"``).
    """

    kind: str = "pool"
    address: str | None = None

    def __str__(self) -> str:
        if self.kind == "pool":
            return "pool"
        return "ray" if self.address is None else self.address

    def check_installed(self) -> None:
        """Raise :class:`~cdsp.exceptions.MissingExtraError` now, before any work, when Ray is needed and missing."""
        if self.kind == "ray":
            from cdsp._extras import require_extra

            require_extra("ray", "--executor ray (Ray)")

    @property
    def is_local(self) -> bool:
        """True when the tasks run on this machine with ``jobs`` workers."""
        return self.address is None


POOL = Executor()


def parse_executor(value: str | Executor | None) -> Executor:
    """An :class:`Executor` from ``"pool"``, ``"ray"``, ``"ray://HOST:PORT"``, ``"HOST:PORT"`` or ``"auto"``.

    Raises:
        ParameterError: Anything else; the message lists the accepted forms.
    """
    if value is None:
        return POOL
    if isinstance(value, Executor):
        return value
    text = str(value).strip()
    if text == "pool":
        return POOL
    if text == "ray":
        return Executor("ray")
    if text == "auto" or (text.startswith("ray://") and _ADDRESS.fullmatch(text[6:])) or _ADDRESS.fullmatch(text):
        return Executor("ray", text)
    raise ParameterError(
        f"expected an executor 'pool', 'ray' (a local Ray), 'ray://HOST:PORT' (Ray Client) or 'HOST:PORT' / "
        f"'auto' (a Ray cluster), got {text!r}"
    )


def executor_argument(text: str) -> Executor:
    """argparse type of ``--executor``."""
    try:
        return parse_executor(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_executor_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--executor`` to a command that runs independent tasks."""
    parser.add_argument("--executor", type=executor_argument, default=POOL, metavar="pool|ray|ray://HOST:PORT",
                        help="where the tasks run: pool (default: --jobs worker processes here), ray (a local Ray "
                        "with --jobs CPUs, needs the 'ray' extra), ray://HOST:PORT or HOST:PORT (a Ray cluster; "
                        "its CPUs decide how many tasks run at once)")  # fmt: skip
