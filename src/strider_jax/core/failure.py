"""Failure codes carried per design: a failed step is a result, never an exception."""

from __future__ import annotations

import enum

__all__ = ["Failure"]


class Failure(enum.IntEnum):
    """Outcome of one simulated step (stored as int32 per design).

    Each member's :attr:`message` says what happened; see ``docs/model.md``.
    """

    OK = 0
    INFEASIBLE_START = 1
    IMMEDIATE_CONTACT = 2
    NO_TOUCHDOWN = 3
    FELL = 4
    LANDED_BEHIND = 5
    DIVERGED = 6
    NO_LIFTOFF = 7

    @property
    def label(self) -> str:
        """Lower-case name used in tables and JSON (``"no_touchdown"``)."""
        return self.name.lower()

    @property
    def message(self) -> str:
        """A readable explanation of the outcome."""
        return _MESSAGES[self]

    @classmethod
    def from_label(cls, label: str) -> Failure:
        """The member whose :attr:`label` is ``label``."""
        try:
            return cls[label.upper()]
        except KeyError:
            known = ", ".join(m.label for m in cls)
            raise ValueError(f"unknown failure label {label!r}; known: {known}") from None


_MESSAGES = {
    Failure.OK: "the swing foot touched down ahead of the stance pin",
    Failure.INFEASIBLE_START: "no start pose puts the swing foot on the ground with the CG "
    "at cg_offset (the leg cannot reach the ground, or the pelvis cannot point down)",
    Failure.IMMEDIATE_CONTACT: "strict contact: the swing foot penetrated the ground before "
    "it first rose above arm_height",
    Failure.NO_TOUCHDOWN: "the swing foot was still in the air (or never armed) at t_max",
    Failure.FELL: "the stance link passed the horizontal before touchdown",
    Failure.LANDED_BEHIND: "the swing foot touched down behind (or on) the stance pin",
    Failure.DIVERGED: "the state became non-finite or exceeded the speed bound (or the "
    "design, reaching the engine unchecked, breaks a parameter range)",
    Failure.NO_LIFTOFF: "liftoff contact: the swing foot never left the ground: its normal "
    "force was still positive at t_max, or the foot jammed (the slide it had to start has no "
    "solution with this mu: Painleve's paradox)",
}
