"""Keyword arguments forwarded through ``**options``: an unknown one is named, with the valid ones."""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Callable, Iterable, Mapping

from cdsp.exceptions import ParameterError


def keyword_names(function: Callable, *, exclude: Iterable[str] = ()) -> tuple[str, ...]:
    """The names ``function`` accepts as keywords (its positional-only and ``*``/``**`` ones aside)."""
    skipped = set(exclude)
    accepted = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return tuple(
        name for name, parameter in inspect.signature(function).parameters.items()
        if parameter.kind in accepted and name not in skipped
    )  # fmt: skip


def check_keywords(function: str, given: Mapping[str, object] | Iterable[str], valid: Iterable[str]) -> None:
    """Raise :class:`~cdsp.exceptions.ParameterError` for a keyword of ``given`` not in ``valid``.

    Args:
        function: the public function's name, as the user called it (``"read_recordings"``).
        given: the keywords passed (a mapping or their names).
        valid: every keyword the function accepts, its own and those it forwards.

    Raises:
        ParameterError: naming the unknown keywords, the closest valid one, and all valid ones.
    """
    valid = sorted(set(valid))
    unknown = [name for name in given if name not in valid]
    if not unknown:
        return
    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, valid, n=1)
        hints.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
    noun = "keyword argument" if len(unknown) == 1 else "keyword arguments"
    raise ParameterError(f"{function}() got an unknown {noun} {', '.join(hints)}; valid keywords: {', '.join(valid)}")
