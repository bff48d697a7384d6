"""Controllers made of controllers: one whose clock starts later (:class:`Shifted`) and a sequence of them
(:class:`Segments`), e.g. a writing session of stage-2 replays and joint moves under one collision monitor.
Each shares the diagnostics record of the controller it runs."""

from __future__ import annotations

from itech_arm.robot import Command, Controller, State


class Shifted(Controller):
    """A controller whose clock starts at ``t0``."""

    def __init__(self, inner: Controller, t0: float) -> None:
        self.inner, self.t0 = inner, t0
        self.diagnostics = inner.diagnostics

    def update(self, state: State) -> Command:
        return self.inner.update(state._replace(t=state.t - self.t0))


class Segments(Controller):
    """Segments run one after another: ``(start tick, controller)`` pairs, sorted."""

    def __init__(self, segments: list[tuple[int, Controller]], dt: float) -> None:
        self.segments = segments
        self.dt = dt
        self._i = 0

    def update(self, state: State) -> Command:
        k = int(round(state.t / self.dt))
        while self._i + 1 < len(self.segments) and k >= self.segments[self._i + 1][0]:
            self._i += 1
        return self.segments[self._i][1].update(state)
