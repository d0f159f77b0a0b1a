"""The one exception type for bad user input: the command line prints it on one line."""


class Bike8dError(ValueError):
    """Bad input from a user (file, field or value); the message names the offender."""
