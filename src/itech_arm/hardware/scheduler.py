"""mdport's scheduler: who goes on the line next.

* **Fair queueing.** Each client (ZeroMQ identity) has its own queue; queues are served round robin, so a chatty
  program cannot starve a quiet one; at most ``queue_limit`` requests wait per client.
* **A priority lane** for real-time streams (:class:`~itech_arm.hardware.robot.HardwareRobot`'s control cycle):
  its requests run whole, back to back, ahead of ordinary work, but never more than ``priority_burst`` in a
  row while ordinary work waits (then one ordinary transaction goes: the priority lane may fill the line, but
  cannot starve everyone else).
* **Preemption between transactions.** An ordinary request is served one transaction at a time, and waiting
  priority work goes first between two of its transactions: however long another client's batch is, a
  control cycle waits for at most the one transaction on the line.
* **Dropping work nobody waits for.** :meth:`Scheduler.drop_client` removes everything a vanished client had
  queued.

No I/O here: :class:`~itech_arm.hardware.mdport.Mdport` feeds it :class:`Job` s and runs what it picks.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

from itech_arm.hardware.protocol import Request, Result


@dataclass
class Job:
    """One request in mdport: who asked (ZeroMQ routing frames), what, when it arrived (``time.monotonic``),
    its deadline, and how far it has got."""

    ident: bytes
    envelope: list[bytes]
    req: Request
    t_in: float
    t_perf: float
    deadline: float
    results: list[Result] = field(default_factory=list)
    failed: bool = False
    silent: set[int] = field(default_factory=set)  # devices that did not answer earlier in this request
    t_start: float = 0.0  # perf_counter when its first transaction started
    line0: float = 0.0  # the line-wait counter then
    t_probe: float = 0.0  # perf_counter of the last check that its client is still there

    @property
    def priority(self) -> bool:
        return self.req.priority

    @property
    def done(self) -> bool:
        return len(self.results) >= len(self.req.transactions)


Lane = collections.OrderedDict[bytes, collections.deque[Job]]


class Scheduler:
    """The queues. :meth:`add` a job, :meth:`pick` the next one to advance (a priority job is run whole, an
    ordinary one by one transaction, then handed back with :meth:`resume` unless it is done)."""

    def __init__(self, *, queue_limit: int = 256, priority_burst: int = 2) -> None:
        self.queue_limit = queue_limit
        self.priority_burst = priority_burst
        self.normal: Lane = collections.OrderedDict()
        self.prio: Lane = collections.OrderedDict()
        self.current: Job | None = None  # the ordinary job in progress
        self.queued = 0
        self.queue_max = 0
        self._streak = 0

    def add(self, job: Job) -> str | None:
        """Queue ``job``; returns why it was refused (its client's queue is full), or None."""
        lane = self.prio if job.priority else self.normal
        q = lane.get(job.ident)
        if q is None:
            q = lane[job.ident] = collections.deque()
        if len(q) >= self.queue_limit:
            return f"{len(q)} requests already queued (limit {self.queue_limit})"
        q.append(job)
        self.queued += 1
        self.queue_max = max(self.queue_max, self.queued)
        return None

    @staticmethod
    def _pop(lane: Lane) -> Job:
        ident, q = next(iter(lane.items()))
        job = q.popleft()
        del lane[ident]
        if q:
            lane[ident] = q  # to the back of the round
        return job

    def pick(self) -> Job | None:
        """The job to advance now."""
        normal_waiting = bool(self.normal) or self.current is not None
        if self.prio and (not normal_waiting or self._streak < self.priority_burst):
            self._streak += 1
            self.queued -= 1
            return self._pop(self.prio)
        self._streak = 0
        if self.current is not None:
            job, self.current = self.current, None
            return job
        if self.normal:
            self.queued -= 1
            return self._pop(self.normal)
        return None

    def resume(self, job: Job) -> None:
        """Hand back an ordinary job that has transactions left: it continues at the next :meth:`pick` that
        finds no priority work."""
        self.current = job

    def remove(self, job: Job) -> bool:
        """Take a job out of its queue before it started (its deadline passed); False if it is not queued."""
        lane = self.prio if job.priority else self.normal
        q = lane.get(job.ident)
        if q is None or job not in q:
            return False
        q.remove(job)
        self.queued -= 1
        if not q:
            del lane[job.ident]
        return True

    def drop_client(self, ident: bytes) -> list[Job]:
        """Remove every job of ``ident`` (queued or in progress); returns them."""
        out: list[Job] = []
        for lane in (self.prio, self.normal):
            q = lane.pop(ident, None)
            if q:
                out += q
                self.queued -= len(q)
        if self.current is not None and self.current.ident == ident:
            out.append(self.current)
            self.current = None
        return out

    def drain(self) -> list[Job]:
        """Remove and return every job (shutting down)."""
        out: list[Job] = []
        for lane in (self.prio, self.normal):
            for q in lane.values():
                out += q
            lane.clear()
        if self.current is not None:
            out.append(self.current)
            self.current = None
        self.queued = 0
        return out
