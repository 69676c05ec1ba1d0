"""One error type for bad input: the CLI turns it into a one-line message and exit status 2.

`terminal_safe` is the one way user-supplied text is echoed to a terminal (error messages, log
lines, `info`, `predict-da` and `chat` output): what a terminal would interpret is shown escaped.
"""

from __future__ import annotations

import re
from typing import Any

#: C0/C1 control characters (ESC, NUL, tab, newline ...), DEL, and the Unicode line separators and
#: bidirectional overrides that can reorder or hide what a terminal shows.
_UNSAFE = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\u202a-\u202e\u2066-\u2069]")


def terminal_safe(text: str) -> str:
    """`text` with every character a terminal would interpret (escape sequences, NUL, line breaks)
    written as a Python escape (`\\x1b`, `\\n`), so echoing input cannot drive the terminal and a
    message stays one line."""
    return _UNSAFE.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


def terminal_safe_tree(value: Any) -> Any:
    """`value` (a JSON-like tree: dicts, lists, strings, numbers) with every string, keys included,
    made `terminal_safe`: what a summary prints of a file's values, names and metadata."""
    if isinstance(value, str):
        return terminal_safe(value)
    if isinstance(value, dict):
        return {terminal_safe_tree(k): terminal_safe_tree(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [terminal_safe_tree(v) for v in value]
    return value


class InputError(Exception):
    """Input the toolkit cannot trust. The message names the file and what is wrong (terminal-safe)."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(terminal_safe(f"{self.path}: {reason}"))


def os_error(path: object, exc: OSError, verb: str = "write") -> InputError:
    """The one line an OS error becomes (full disk, quota, read-only folder, no permission, a name
    too long, a file-size limit): the path and the cause, e.g. `cannot write (No space left on device)`."""
    return InputError(path, f"cannot {verb} ({exc.strerror or exc.__class__.__name__})")
