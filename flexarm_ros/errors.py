"""The one error base of the package: what ``flexarm`` and the nodes catch and print as one line.

Every error a user can cause (a bad file, field, parameter or message) derives from
:class:`FlexarmError`; its message names the field, the value and the fix.
"""

from __future__ import annotations


class FlexarmError(Exception):
    """Base of the errors a user's input can cause; the message is one line: field, value, fix."""


class ConfigError(FlexarmError, ValueError):
    """A configuration value is missing, unknown or non-physical; the message says which and why."""
