"""Exceptions raised by aircatch.  The CLI turns each into one line and a non-zero exit."""


class AircatchError(Exception):
    """Base class of every error aircatch raises on purpose."""


class ScenarioError(AircatchError):
    """A scenario file is missing, unreadable or invalid; the message names the field."""


class InvalidStateError(AircatchError):
    """A state or measurement holds a non-finite or impossible value."""


class FrameError(AircatchError):
    """An image frame is empty, of the wrong shape or of the wrong type."""


class WorldError(AircatchError):
    """The simulated world was asked for something it does not have (an unknown body, camera...)."""


class CommsError(AircatchError):
    """The network comms cannot start (a socket, an address, a key) or were used wrongly."""


class ResultsError(AircatchError):
    """A campaign, sweep or reproduce folder is missing, unreadable or malformed; the message
    names the file and what is wrong with it."""
