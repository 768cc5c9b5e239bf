"""The one exception tree of the scheduler package."""

from __future__ import annotations


class SchedulerError(Exception):
    """Root of every error the scheduler raises on purpose."""


class SchedulerConfigError(SchedulerError, ValueError):
    """A configuration value is invalid; the message names the field.

    It is also a ``ValueError`` so that callers validating a whole scenario can catch
    one type for every package.
    """


class UnknownNameError(SchedulerError, KeyError):
    """A registry lookup with a name that is not registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class BusError(SchedulerError):
    """The Zenoh bus could not be opened or used."""
