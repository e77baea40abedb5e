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


def brief(exc: BaseException) -> str:
    """``Type: message`` of a library's exception on one line.

    A multi-line message is reduced to its last line, and an HDF5 error back trace (PyTables, h5py:
    twenty-odd lines of C call sites) to its last line and the innermost cause, e.g.
    ``HDF5ExtError: Unable to open/create file 'x.h5' (bad superblock version number)``.
    """
    text = str(exc)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) > 1:
        cause = ""
        if "HDF5 error back trace" in text:
            stack = text.split("HDF5 error back trace", 1)[1].split("End of HDF5 error back trace", 1)[0]
            msgs = [
                ln.strip() for ln in stack.splitlines() if ln.strip() and not ln.strip().startswith("File ")
            ]
            cause = msgs[-1] if msgs else ""
        text = lines[-1] + (f" ({cause})" if cause and cause != lines[-1] else "")
    return f"{type(exc).__name__}: {text}"
