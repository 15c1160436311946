"""The configuration error every layer raises: floor 0, standard library only.

Controllers, the plant model and drivers declare their config sections as
frozen dataclasses whose ``__post_init__`` cross-checks call :func:`fail`;
the loader (runtime.config) prefixes the section's key path.
"""
from __future__ import annotations

import typing

MESSAGE_CHARS = 240


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""

    def __init__(self, key_path: str, message: str):
        self.key_path = key_path
        # One short line whatever a caller formatted into it: the CLI prints it as is.
        message = " ".join(str(message).split())
        self.message = message if len(message) <= MESSAGE_CHARS else message[: MESSAGE_CHARS - 1] + "…"
        super().__init__(f"{key_path}: {self.message}" if key_path else self.message)

    def __reduce__(self):
        # A worker process's error reaches the parent (sweeps, run_many) as the same
        # ConfigError; the default reduce would call __init__ with one argument.
        return (type(self), (self.key_path, self.message))


def fail(key_path: str, message: str) -> typing.NoReturn:
    raise ConfigError(key_path, message)
