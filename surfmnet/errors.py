"""The package's error types: a bad input file, and a bad configuration key."""

from __future__ import annotations

import os


class InputError(ValueError):
    """A user-supplied file is unusable. ``str(err)`` is ``"<path>: <problem>"``."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(ValueError):
    """A configuration mistake; the message names the key."""
