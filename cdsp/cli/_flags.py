"""The options that fix a library error, named when the error reaches the user through the CLI.

The library's messages speak of its Python keywords (``align_goals=True``) or of what to do
("declare the columns"); on the command line the fix is an option. One table maps each keyword
to its options and to the phrases of the messages that call for it; :func:`with_flags` appends
the options the running command has, e.g. ``... (fix with --align-goals)``.
"""

from __future__ import annotations

import re
from collections.abc import Collection

#: Python keyword -> (its command-line options, alternatives; phrases of the library's messages
#: that call for it, as regular expressions, case-insensitive).
KEYWORD_FLAGS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "columns": (("--columns",), (r"declare the columns", r"no declared columns", r"or declare them", r"\bcolumns=")),
    "clock": (("--rate", "--duration"), (r"declare a clock \(", r"need a declared clock", r"\bclock=")),
    "quaternion_order": (("--quaternion-order",), (r"declare the quaternion order", r"declare the order",
                                                   r"quaternion order \S+ was declared", r"\bquaternion_order=")),
    "time_unit": (("--time-unit",), (r"time unit \S+ was declared", r"\btime_unit=")),
    "align_goals": (("--align-goals",), (r"align the goals", r"\balign_goals=True")),
    "max_goal_spread": (("--max-goal-spread",), (r"\bmax_goal_spread\b",)),
    "max_goal_angle": (("--max-goal-angle",), (r"\bmax_goal_angle\b",)),
    "position_scale": (("--convert-units",), (r"check their unit", r"and units", r"\bposition_scale\b")),
    "normalize_quaternions": (("--normalize-quaternions",), (r"opt in to normalising", r"\bnormalize_quaternions\b")),
    "topic": (("--topic",), (r"\btopic=", r"name the topic to read")),
    "gamma": (("--gamma",), (r"\bgamma=",)),
    "n_components": (("--components",), (r"\bn_components=",)),
    "protocols": (("--protocols",), (r"\bprotocols=",)),
}  # fmt: skip


def flags_for(message: str, options: Collection[str]) -> list[str]:
    """The fixes ``message`` calls for, among ``options`` (the running command's), each as its text.

    An option the message already names is left out; alternatives are joined by "or".
    """
    found = []
    for flags, phrases in KEYWORD_FLAGS.values():
        present = tuple(flag for flag in flags if flag in options)
        if not present or any(re.search(rf"{re.escape(flag)}\b", message) for flag in flags):
            continue
        if any(re.search(phrase, message, flags=re.IGNORECASE) for phrase in phrases):
            found.append(" or ".join(present))
    return list(dict.fromkeys(found))


def with_flags(message: str, options: Collection[str]) -> str:
    """``message`` with the options that fix it appended, ``... (fix with --align-goals)``."""
    found = flags_for(message, options)
    return f"{message} (fix with {', '.join(found)})" if found else message
