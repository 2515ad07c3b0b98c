"""Observer times: each observer fires on the uniform grid ``k * every``.

Time stepping lands exactly on the next event time (:func:`capsule_fem.stepping.timestep.
land_on_event`), so records sit on the grid and a resumed run takes exactly the steps of
an uninterrupted one.  With ``output.interpolate_diagnostics`` the diagnostics records are
passed instead and taken from the passing step's dense output, still at ``k * every``
(capsule_fem.run.loop.Segment._fire_crossed).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["EVENT_TOL", "Schedule"]

# two event times closer than this (relative to the interval) are the same time
EVENT_TOL = 1e-9


@dataclass
class Schedule:
    """Fires at ``index * every``; ``index`` is the next firing (kept in checkpoints)."""

    every: float
    index: int = 0

    @property
    def next_time(self) -> float:
        return self.index * self.every

    def due(self, t: float) -> bool:
        return t >= self.next_time - EVENT_TOL * self.every

    def advance_past(self, t: float) -> None:
        while self.due(t):
            self.index += 1
