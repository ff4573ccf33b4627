"""A child of ``quadsitl up`` ends when its launcher ends, by any signal (SIGKILL too).

The launcher starts the plant and the autopilot as session leaders (so a
Ctrl-C in the terminal reaches only the launcher, which stops them in order);
a session leader does not get the terminal's SIGHUP, and nothing tells it
that a SIGKILLed launcher is gone.  So each child, at its start, asks Linux
to send it :data:`DEATH_SIGNAL` when its parent dies (``prctl(PR_SET_PDEATHSIG)``,
through ctypes) and then checks that the parent it was started by is still
its parent (the launcher may have died before the ``prctl``).  Where
``prctl`` is not available, a daemon thread watches the parent's pid instead
(:data:`WATCH_PERIOD_S`).

Until the child's loop is running, the signal's default action ends it at
once; :func:`stop_on_parent_death` then makes it the loop's clean stop (ports
and logs closed) with :data:`GRACE_S` to finish, after which SIGALRM's
default action ends the process without needing any more of a busy CPU.

The launcher names itself in the child's environment (:data:`PARENT_ENV`);
a process started any other way is left alone.  The child's side is armed by
``quadsitl plant`` and ``quadsitl autopilot`` (``gcs_tools.cli``), the commands
the launcher starts its children with: the processes' own packages know
nothing of launchers.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import signal
import sys
import threading
import time

log = logging.getLogger(__name__)

PARENT_ENV = "QUADSITL_PARENT_PID"
PR_SET_PDEATHSIG = 1            # <linux/prctl.h>
DEATH_SIGNAL = signal.SIGUSR2   # unused otherwise; default action: terminate
WATCH_PERIOD_S = 0.25           # the fallback's poll: well inside the 2 s promise
GRACE_S = 1.2                   # clean stop, then SIGALRM: gone within the 2 s promise


def child_env(env: dict) -> dict:
    """``env`` with this process named as the parent the child must die with."""
    out = dict(env)
    out[PARENT_ENV] = str(os.getpid())
    return out


def _prctl_pdeathsig(signum: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int, signum: int) -> None:
    while os.getppid() == parent:
        time.sleep(WATCH_PERIOD_S)
    log.warning("launcher (pid %d) gone: stopping", parent)
    os.kill(os.getpid(), signum)


def die_with_parent(signum: int = DEATH_SIGNAL) -> str:
    """Arrange for ``signum`` when the launcher named in :data:`PARENT_ENV` dies.

    Returns how: ``"pdeathsig"``, ``"watch"`` (the thread), or ``"none"`` (not started
    by a launcher)."""
    value = os.environ.get(PARENT_ENV)
    if not value:
        return "none"
    try:
        parent = int(value)
    except ValueError:
        log.warning("%s=%r is not a pid: not watching the launcher", PARENT_ENV, value)
        return "none"
    how = "pdeathsig" if _prctl_pdeathsig(signum) else "watch"
    if how == "watch":
        threading.Thread(target=_watch, args=(parent, signum), name="lifeline",
                         daemon=True).start()
    if os.getppid() != parent:          # the launcher died before we asked
        log.warning("launcher (pid %d) gone before start: stopping", parent)
        os.kill(os.getpid(), signum)
    return how


def stop_on_parent_death(stop, grace_s: float = GRACE_S) -> None:
    """From now on the launcher's death calls ``stop()`` (the loop's clean stop) and ends
    the process ``grace_s`` later if the stop has not."""
    if not os.environ.get(PARENT_ENV):
        return

    def on_death(_signum, _frame):
        log.warning("launcher gone: stopping (at most %.1f s)", grace_s)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.setitimer(signal.ITIMER_REAL, grace_s)
        stop()
    signal.signal(DEATH_SIGNAL, on_death)
