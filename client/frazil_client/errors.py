"""The client's errors. Their own module, so that api.py and progress.py both import them
and neither imports the other (issue 30: the import circle)."""
from __future__ import annotations

from typing import Optional


class FrazilError(Exception):
    """An error from the service, or from reaching it. `status` is the HTTP status (0 when
    the service could not be reached), `field` the offending field when there is one,
    `hint` what to do."""

    def __init__(self, message: str, status: int = 0, field: Optional[str] = None, hint: Optional[str] = None,
                 problem: Optional[dict] = None):
        self.message, self.status, self.field, self.hint = message, status, field, hint
        self.problem = problem or {}
        super().__init__(f"{message}\n  {hint}" if hint else message)


class StreamRefused(FrazilError):
    """The service does not offer this stream: an older service without the route (404, 405,
    501), a proxy in between that refuses it, the cap on your open streams (429), or no
    connection for it at all. `Job.wait()` and `frazil watch` poll instead (issue 28)."""
