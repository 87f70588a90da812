"""How a trial of the passing task ends (HFO-style cases) and the generic :class:`modlearn.Outcome`
of each: ``info["outcome"]`` is the generic one, ``info["outcome_detail"]`` the case's value."""

from __future__ import annotations

import enum

from modlearn import Outcome


class PassOutcome(enum.Enum):
    """The passing task's end cases; the value is the name the metrics record."""

    NONE = "none"  #: the trial is running
    SUCCESS_LEFT = "success_left"  #: the kicked ball reached the left teammate untouched by the opponent
    SUCCESS_RIGHT = "success_right"  #: the kicked ball reached the right teammate untouched by the opponent
    INTERCEPTED = "intercepted"  #: the opponent touched the ball
    OUT_OF_BOUNDS = "out_of_bounds"  #: the ball hit a wall after a kick or left the field
    BALL_STOPPED = "ball_stopped"  #: the kicked ball came to rest outside every reception zone
    TIMEOUT = "timeout"  #: ``max_frames`` frames passed (a truncation, not a termination)

    @property
    def outcome(self) -> Outcome:
        """The generic outcome of this case."""
        return _GENERIC[self]

    @property
    def is_success(self) -> bool:
        return _GENERIC[self] is Outcome.SUCCESS


_GENERIC = {
    PassOutcome.NONE: Outcome.NONE,
    PassOutcome.SUCCESS_LEFT: Outcome.SUCCESS,
    PassOutcome.SUCCESS_RIGHT: Outcome.SUCCESS,
    PassOutcome.INTERCEPTED: Outcome.FAILURE,
    PassOutcome.OUT_OF_BOUNDS: Outcome.FAILURE,
    PassOutcome.BALL_STOPPED: Outcome.FAILURE,
    PassOutcome.TIMEOUT: Outcome.TIMEOUT,
}
