"""The one base class of the errors a user can fix.

A `UserError` says what is wrong with something the user gave or did (a scenario or
data file, a bus that cannot be opened, a library not built, a trace missing) and what
to do about it. `pyhil` prints its message as one line and exits 2. Every other
exception is a bug: it keeps its traceback.
"""

from __future__ import annotations


class UserError(Exception):
    """A problem the user can fix; the message says which and how."""


__all__ = ["UserError"]
