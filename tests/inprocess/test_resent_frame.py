"""A resent lockstep frame changes nothing but the answer sent again (issue 18).

In lockstep the plant resends a frame that got no answer in ``resend_timeout_s`` (the
answer was lost, or came late).  The autopilot recognises it by the ``time_usec`` of the
HIL_SENSOR that closes it and repeats its answer.  Its other messages (RAW_RPM, HIL_GPS,
ODOMETRY, BATTERY_STATUS ...) were used the first time: used again, a rotor speed would
be corrected twice and a GPS fix fused twice, and a run with a resend would fly
differently from one without.

Here the in-process loop (the same autopilot object and bytes as ``quadsitl up
--lockstep``, on a memory wire) delivers every datagram of the plant to the autopilot
twice, as a resend after every frame would, and the run is compared bit for bit with one
that has no resend.
"""

from __future__ import annotations

import numpy as np

from gcs_tools.inprocess import InProcessLoop

_SCHEDULE = None
DURATION_S = 8.0        # aligned, converged, armed and climbing: RAW_RPM and HIL_GPS flow


def schedule():
    global _SCHEDULE
    if _SCHEDULE is None:
        from autopilot.schedule import design_schedule
        _SCHEDULE = design_schedule()
    return _SCHEDULE


def _run(run_dir, resend: bool):
    with InProcessLoop.build(seed=3, estimator="ekf", takeoff_alt_m=1.5, run_dir=run_dir,
                             duration_s=DURATION_S, schedule=schedule()) as loop:
        if resend:
            wire, a = loop.wire, loop.addresses
            deliver = wire.deliver

            def twice(data, sender, addr):
                deliver(data, sender, addr)
                if sender == a.plant and addr == a.autopilot_hil:
                    deliver(data, sender, addr)       # the plant's resend: the same bytes

            wire.deliver = twice
        assert loop.run() == "duration reached"
        ap = loop.ap
        est = ap.source.est
        out = {"state": est.state(), "health": est.health(),
               "rotor_filter": list(ap.rotor_filter.estimate), "omega": ap.omega.tolist(),
               "frames": ap.frames, "duplicates": ap.duplicates, "u": ap.u.tolist()}
    out["truth"] = (run_dir / "truth.npy").read_bytes()
    out["control"] = (run_dir / "control.npy").read_bytes()
    return out


def test_a_resent_frame_changes_nothing_but_the_answer_sent_again(tmp_path):
    once = _run(tmp_path / "once", resend=False)
    twice = _run(tmp_path / "twice", resend=True)
    control = np.load(tmp_path / "once" / "control.npy")
    # the run did use what a resend would repeat: GPS fixes (home set, position fused) and
    # rotor speeds, in flight
    assert once["state"].home is not None and once["health"].position_ok
    assert -np.nanmin(control["p_d_m"]) > 1.0 and np.all(np.isfinite(once["rotor_filter"]))
    # every frame came twice and was answered as one
    assert once["duplicates"] == 0
    assert twice["frames"] == once["frames"] and twice["duplicates"] == twice["frames"]
    # the estimator, the rotor filter, the control log and the flight: bit for bit
    for key in ("state", "health", "rotor_filter", "omega", "u", "control", "truth"):
        assert twice[key] == once[key], key
