"""Whether the machine has a CPU to spare for a lockstep poll.

In lockstep the plant polls for the autopilot's answer, and the autopilot for the
plant's next frame, instead of blocking at once, because a blocked process wakes
50-100 µs late on a virtual machine, as long as the other side's work for a frame.
Polling pays only while the pair has a CPU each.  When other work wants the CPUs too (a second vehicle, a test's client, a build), the
polling process takes its time from them, and everything runs slower than blocking.

The kernel tells a process how long it waited, runnable, for a CPU: the second field
of ``/proc/self/schedstat`` (its run delay, in ns).  A process polling beside idle
CPUs hardly waits (0.01 % of the time here); three polling processes on two CPUs
wait about a third of it.  So the run delay is measured over each ``every_s`` of
polling, and when it exceeds ``max_wait`` of that time polling stops for
``hold_off_s``, then is tried again.  While busy, the machine is thus polled on for
about ``every_s / (every_s + hold_off_s)`` of the time (5 % with the defaults);
idle, all the time.  Where the file cannot be read, the answer is always yes, as
before this check.

Both processes use this module: it imports nothing of the plant, so the autopilot
may (as it imports ``sitl.errors``) without loading it.
"""

from __future__ import annotations

from typing import Protocol

SCHEDSTAT = "/proc/self/schedstat"


class PollGate(Protocol):
    """What the plant's and the autopilot's lockstep loops ask before they poll."""

    hold_offs: int                     # how often polling was stopped (the stop log's figure)

    def check(self, now: float) -> bool:
        """Whether to poll now (``now``: ``time.monotonic()``)."""
        ...


class SpareCpu:
    """The :class:`PollGate` that reads this process's run delay (module docstring)."""

    def __init__(self, every_s: float = 0.1, hold_off_s: float = 2.0,
                 max_wait: float = 0.1, path: str = SCHEDSTAT):
        self.every_s, self.hold_off_s, self.max_wait = every_s, hold_off_s, max_wait
        self.path = path
        self.hold_offs = 0                # times polling was stopped (for the stop log)
        self._next = float("-inf")        # when to look again
        self._since: tuple[float, int] | None = None   # (wall, run delay) a window began
        self._spare = True

    def run_delay_ns(self) -> int | None:
        """This process's total wait for a CPU, or None where that cannot be read."""
        try:
            with open(self.path, "rb") as f:
                return int(f.read().split()[1])
        except (OSError, IndexError, ValueError):
            return None

    def check(self, now: float) -> bool:
        if now < self._next:
            return self._spare
        delay = self.run_delay_ns()
        if delay is None:
            self._next, self._spare = float("inf"), True     # never again: always yes
            return True
        if self._since is not None:                          # a window of polling ends
            wall0, delay0 = self._since
            waited = (delay - delay0) * 1e-9 / max(now - wall0, 1e-9)
            if waited > self.max_wait:
                self.hold_offs += 1
                self._spare, self._since = False, None
                self._next = now + self.hold_off_s
                return False
        # a new window of polling (after a hold-off, one begins here)
        self._spare, self._since = True, (now, delay)
        self._next = now + self.every_s
        return True
