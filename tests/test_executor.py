"""``--executor``: the forms it takes, and a clear error for anything else."""

import argparse

import pytest

from cdsp.exceptions import ParameterError
from cdsp.executor import POOL, Executor, executor_argument, parse_executor


@pytest.mark.parametrize(("text", "kind", "address"), [
    ("pool", "pool", None), ("ray", "ray", None), ("ray://10.0.0.5:10001", "ray", "ray://10.0.0.5:10001"),
    ("head-node:6379", "ray", "head-node:6379"), ("auto", "ray", "auto"), (" ray ", "ray", None),
])  # fmt: skip
def test_the_accepted_forms(text, kind, address):
    executor = parse_executor(text)
    assert (executor.kind, executor.address) == (kind, address)
    assert executor.is_local == (address is None)


def test_none_and_an_executor_pass_through():
    assert parse_executor(None) is POOL
    assert parse_executor(Executor("ray")) == Executor("ray")
    assert str(Executor("ray", "auto")) == "auto" and str(POOL) == "pool"


@pytest.mark.parametrize("text", ["threads", "ray://", "ray://host", "host:", ":6379", "spark://h:1", ""])
def test_anything_else_names_the_accepted_forms(text):
    with pytest.raises(ParameterError, match="expected an executor 'pool', 'ray'"):
        parse_executor(text)
    with pytest.raises(argparse.ArgumentTypeError, match="ray://HOST:PORT"):
        executor_argument(text)
