"""mdport's statistics: counts by outcome, per device and per client, transaction-time percentiles and where a
request's time goes. The client table is bounded: entries idle for ``client_expiry`` seconds are dropped, and
beyond ``max_clients`` the longest idle goes first (a program opening a new socket per call must not grow
mdport's memory, nor its ``stats`` reply, without bound).
"""

from __future__ import annotations

import collections
import os
import time
from dataclasses import dataclass, field
from typing import Any

from itech_arm.hardware.protocol import Status


@dataclass
class DeviceStats:
    transactions: int = 0
    by_status: collections.Counter[str] = field(default_factory=collections.Counter)
    bus_s: float = 0.0


@dataclass
class ClientStats:
    requests: int = 0
    transactions: int = 0
    errors: int = 0
    last_seen: float = 0.0
    peer: str = ""  # who it is (uid, pid) as the transport reported it


class Stats:
    """Everything ``itech-arm mdport stats`` shows, gathered as mdport runs."""

    def __init__(self, *, client_expiry: float = 60.0, max_clients: int = 256) -> None:
        self.t_start = time.monotonic()
        self.client_expiry = client_expiry
        self.max_clients = max_clients
        self.devices: dict[int, DeviceStats] = collections.defaultdict(DeviceStats)
        self.clients: dict[bytes, ClientStats] = {}
        self.counts: collections.Counter[str] = collections.Counter()
        self.bus_times: collections.deque[float] = collections.deque(maxlen=4096)
        self.timing: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=2048)
        self.clients_expired = 0

    def client(self, ident: bytes, now: float) -> ClientStats:
        """The entry of ``ident`` (created if new), marked as seen now."""
        cs = self.clients.get(ident)
        if cs is None:
            if len(self.clients) >= self.max_clients:
                self.expire(now, force=True)
            cs = self.clients[ident] = ClientStats()
        cs.last_seen = now
        return cs

    def expire(self, now: float, force: bool = False) -> None:
        """Drop clients idle longer than the expiry; with ``force``, also the longest idle until there is room."""
        old = [k for k, c in self.clients.items() if now - c.last_seen > self.client_expiry]
        for k in old:
            del self.clients[k]
        self.clients_expired += len(old)
        if force:
            while len(self.clients) >= self.max_clients:
                k = min(self.clients, key=lambda i: self.clients[i].last_seen)
                del self.clients[k]
                self.clients_expired += 1

    def transaction(self, device: int, status: Status, seconds: float, client: ClientStats | None) -> None:
        ds = self.devices[device]
        ds.transactions += 1
        ds.by_status[status.name.lower()] += 1
        ds.bus_s += seconds
        self.bus_times.append(seconds)
        self.counts[status.name.lower()] += 1
        if client is not None:
            client.transactions += 1
            if status != Status.OK:
                client.errors += 1

    def request_timing(self, queued: float, line: float, total: float) -> None:
        """Where one request's time went (s): queued, on the line, and its whole stay."""
        self.timing.append((queued, line, total))

    def _timing(self) -> dict[str, float | None]:
        """Medians (us) over the last requests: queued, on the line, mdport's own (arrival to reply sent, less
        queue and line), and the whole stay."""
        if not self.timing:
            return {"queued": None, "line": None, "own": None, "total": None}
        q = sorted(x[0] for x in self.timing)
        ln = sorted(x[1] for x in self.timing)
        own = sorted(x[2] - x[0] - x[1] for x in self.timing)
        tot = sorted(x[2] for x in self.timing)
        m = len(q) // 2
        return {
            "queued": round(q[m] * 1e6, 1),
            "line": round(ln[m] * 1e6, 1),
            "own": round(own[m] * 1e6, 1),
            "total": round(tot[m] * 1e6, 1),
        }

    def as_dict(self) -> dict[str, Any]:
        times = sorted(self.bus_times)

        def pct(p: float) -> float | None:
            return round(times[min(len(times) - 1, int(p * len(times)))] * 1e3, 3) if times else None

        now = time.monotonic()
        self.expire(now)
        return {
            "uptime_s": round(now - self.t_start, 3),
            "counts": dict(self.counts),
            "cpu_s": round(time.process_time(), 6),
            "cpu_user_s": round(os.times().user, 3),
            "cpu_system_s": round(os.times().system, 3),
            "transaction_ms": {"p50": pct(0.5), "p99": pct(0.99), "max": pct(1.0), "samples": len(times)},
            "request_us": self._timing(),
            "devices": {
                str(d): {
                    "transactions": s.transactions,
                    "by_status": dict(s.by_status),
                    "mean_ms": round(s.bus_s / s.transactions * 1e3, 3) if s.transactions else None,
                }
                for d, s in sorted(self.devices.items())
            },
            "clients": {
                ident.hex(): {
                    "requests": c.requests,
                    "transactions": c.transactions,
                    "errors": c.errors,
                    "idle_s": round(now - c.last_seen, 3),
                    "peer": c.peer,
                }
                for ident, c in self.clients.items()
            },
            "clients_expired": self.clients_expired,
        }
