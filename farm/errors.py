"""The one error type of the farm tool: bad input or a state the user can fix, printed as one line."""


class FarmError(Exception):
    pass
