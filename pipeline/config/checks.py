"""Start-up checks of config values: one line naming the key, its value and what is wrong.

The structured configs of this package are the single source of every default
and of every valid value: choices are :class:`enum.StrEnum` fields (OmegaConf
rejects any other value while composing, naming the key), and ranges are
checked in each dataclass's ``__post_init__`` with :func:`require`, which runs
when :func:`pipeline.config.resolve_config` turns the composed config into
typed objects at start-up, before any stage works.
"""

from __future__ import annotations

from typing import Any

from pipeline.core.vocabulary.errors import ConfigError


def require(ok: bool, key: str, value: Any, what: str) -> None:
    """Raise :class:`ConfigError` ``"<key> <what>, got <key>=<value>"`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{key} {what}, got {key}={value!r}")
