"""One error type for bad input: the CLI turns it into a one-line message and exit status 2."""

from __future__ import annotations


class InputError(Exception):
    """Input the toolkit cannot trust. The message names the file and what is wrong."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")
