"""The errors of fimrh_client: every failure is a FimrhError, with a message that says what is
wrong and what to do."""


class FimrhError(Exception):
    """Base class of every fimrh_client error."""


class ProtocolMismatch(FimrhError):
    """A service holds another protocol version or layout than this client's."""


class ServiceNotFound(FimrhError):
    """A run's service does not exist (yet): the run id is wrong, or the run has not started."""


class RunTimeout(FimrhError):
    """Nothing arrived (or nobody came) within the time allowed."""


class Stopped(FimrhError):
    """A termination signal (SIGINT, SIGTERM) arrived."""


class FlightFileError(FimrhError):
    """A recorded-flight CSV is malformed; the message names the line."""
