"""The one exception hierarchy of SwarmCity.

Every user-facing failure is a :class:`SwarmCityError`; the CLI turns it into a one-line message
and a non-zero exit code, with no traceback. Programming errors stay ordinary Python exceptions.
"""

from __future__ import annotations


class SwarmCityError(Exception):
    """Base of every error SwarmCity raises on purpose. ``exit_code`` is what the CLI returns."""

    exit_code: int = 1


class ConfigError(SwarmCityError):
    """A scenario file, a ``--set`` override or a parameter is wrong.

    The message names the source (file or ``--set``), the dotted field and what was expected.
    """

    exit_code = 2

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        where = f"{source}: " if source else ""
        what = f"field '{field}': " if field else ""
        super().__init__(f"{where}{what}{problem}")


class InputError(SwarmCityError):
    """A user-supplied file (network, routes, log) is missing or unreadable."""

    exit_code = 2


class CityBuildError(SwarmCityError):
    """Building the network or the demand failed (netconvert, duarouter, ...)."""


class SimulationError(SwarmCityError):
    """The co-simulation could not continue (SUMO aborted, libsumo already running, ...)."""


class LogFormatError(SwarmCityError):
    """A file is not an MCAP log of SwarmCity, or of an incompatible version."""

    exit_code = 2


class LogWriteError(SwarmCityError):
    """The log could not be written (disk full, file-size limit, I/O error). The message says what
    happened, where the partial log is and up to which simulated time it is readable. Exit 2, as
    for the other conditions the user has to fix before running again (here: free the space)."""

    exit_code = 2
