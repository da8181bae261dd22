"""The commissioning errors: one line saying what was ambiguous or missing."""

from __future__ import annotations

from agent.errors import InputError


class CommissioningError(InputError):
    """The recording or the taught samples do not pin the geometry down; the message says why."""
