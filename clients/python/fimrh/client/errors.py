"""The errors of fimrh.client: every failure is a FimrhError, with a message that says what is
wrong and what to do."""


class FimrhError(Exception):
    """Base class of every fimrh.client error."""


class ProtocolMismatch(FimrhError):
    """A service holds another protocol version or layout than this client's."""


class ServiceNotFound(FimrhError):
    """A run's service does not exist (yet): the run id is wrong, or the run has not started."""


class RunTimeout(FimrhError):
    """Nothing arrived (or nobody came) within the time allowed."""


class Stopped(FimrhError):
    """A termination signal (SIGINT, SIGTERM, or Ctrl-C's KeyboardInterrupt) arrived while the
    client waited, or before."""


class FlightFileError(FimrhError):
    """A recorded-flight CSV is malformed; the message names the line."""


class ConfigError(FimrhError):
    """A config cannot be read, lacks a key a client needs, or asks for something the client
    does not implement; the message names the key."""


class NoHistory(UserWarning):
    """A warning: an observer's first message is not the run's first, so it started late.

    A run's services keep no history (history size 0, docs/protocol.md), so what was sent
    before a subscriber existed is gone; start an observer before the run."""
