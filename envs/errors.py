"""The project's error for bad input: a config value, file or argument that it refuses.

Its own module so that every layer can raise it without importing the config machinery
(``envs.config`` re-exports it).
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value, file or argument that the project refuses; the message names it.

    A subclass of ``ValueError`` (the public contract: bad config raises ``ValueError``); the CLI
    prints these as one line and lets every other exception show its traceback.
    """


def require(condition: bool, key: str, message: str) -> None:
    """Raise :class:`ConfigError` ``"<key>: <message>"`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(f"{key}: {message}")
