"""Errors S3 raises on bad input or a broken installation.

Every error says what is wrong and, where there is one, the fix, in one message, so that a node
can put it in a status message and keep serving.
"""

from __future__ import annotations


class S3Error(Exception):
    """Base of every error S3 raises on purpose."""


class SetupError(S3Error):
    """The environment is missing a package, an asset or a tool; the message names the fix."""


class ModelError(S3Error):
    """A robot model file is missing, unreadable, or lacks what S3 needs."""


class LaunchError(S3Error):
    """A launch file is malformed or a node of it failed to start."""
