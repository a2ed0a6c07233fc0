"""Imports every command module so that each registers itself on the app (one line per module)."""

from . import config_cmd  # noqa: F401
