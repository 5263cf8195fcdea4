"""What the service refuses, as domain exceptions; `pcc.gateway.api.errors` maps each to one HTTP status.

The service never speaks HTTP: a router calls it and lets these propagate, so the same refusal
reads the same from every endpoint (and from a replay or a test that drives the service directly).
"""

from __future__ import annotations


class ServiceError(Exception):
    """Base of every refusal; `str(exc)` is the message shown to the user."""


class InvalidRequest(ServiceError):
    """The request cannot be honoured as asked (bad points, a degenerate fit, a bad model)."""


class NotFound(ServiceError):
    """The thing asked for does not exist."""


class Conflict(ServiceError):
    """The request clashes with what the service is doing or has (a capture running, or refused)."""


class NotReady(ServiceError):
    """The service has nothing to answer yet (no position produced so far)."""


class StorageUnavailable(ServiceError):
    """The database did not answer; nothing was changed (what is not stored is not applied)."""

    @classmethod
    def because(cls, what: str, exc: BaseException) -> StorageUnavailable:
        return cls(f"database unavailable{', ' + what if what else ''}: {exc.__class__.__name__}")
