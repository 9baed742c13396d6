"""Exception types shared by every layer.

`InputError` is a user mistake (bad job file, bad mesh, bad option): the CLI prints its
one-line message and exits with status 2, without a traceback. `SimulationError` is a
run that went wrong numerically (NaN, runaway energy, overlaps): the driver writes what it
has and the CLI exits with status 3.
"""


import re


class PdemError(Exception):
    """Base class of pdem's own errors."""

    exit_status = 1


class InputError(PdemError):
    """Bad user input. `messages` holds one line per problem found (a message that arrives
    with line breaks, say from a reader library, is joined into one line)."""

    exit_status = 2

    def __init__(self, messages):
        if isinstance(messages, str):
            messages = [messages]
        self.messages = [re.sub(r"\s*\n\s*", " ", str(m).strip()) for m in messages]
        super().__init__("\n".join(self.messages))


class SimulationError(PdemError):
    """A run that cannot continue (blow-up, lost blocks)."""

    exit_status = 3
