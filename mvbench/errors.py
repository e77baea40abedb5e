"""The one exception type for bad input: the CLI prints it as one line and exits with code 2."""

from __future__ import annotations

import os


class InputError(Exception):
    """Bad input from the user's files or arguments.

    Args:
        path: the file (or directory) at fault, or None when the problem is an argument.
        problem: what is wrong, in one short sentence.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)
