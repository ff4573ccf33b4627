"""``quadsitl mission upload|download|clear``: mission, fence and rally over MAVLink.

``upload FILE`` reads and checks the whole file first (a fault names the line
or JSON key, and nothing is sent), then uploads the mission, and for a
``.plan`` the fence and rally lists too (an empty list clears that type, as
QGroundControl does).  ``download FILE`` writes a ``.plan`` (mission, fence,
rally, planned home = the vehicle's HOME_POSITION) or, for any other
extension, ``QGC WPL 110`` (mission only).  ``clear`` empties the vehicle's
lists (``--type`` to pick one).
"""

from __future__ import annotations

import logging
import sys

from . import planfile
from .errors import UserError
from .link import mavlink
from .mission_transfer import (MISSION_TYPE_NAMES, Clear, Download, Status, Upload,
                               run_transfer)
from .planfile import MissionFileError, Plan
from .vehicle import Target, add_connection_arguments, connect

log = logging.getLogger(__name__)

TYPES = {"mission": mavlink.MAV_MISSION_TYPE_MISSION, "fence": mavlink.MAV_MISSION_TYPE_FENCE,
         "rally": mavlink.MAV_MISSION_TYPE_RALLY}


class _Progress:
    """An in-place 'uploading mission 3/12' line on a terminal; quiet otherwise."""

    def __init__(self, verb: str, stream=None):
        self.verb = verb
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.shown = False

    def __call__(self, transfer) -> None:
        if not self.tty:
            return
        done, total = transfer.progress()
        kind = MISSION_TYPE_NAMES[transfer.mission_type]
        self.stream.write(f"\r{self.verb} {kind} {done}/{total} ")
        self.stream.flush()
        self.shown = True

    def end(self) -> None:
        if self.shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.shown = False


def upload_plan(link, target: Target, plan: Plan, types=None) -> list[str]:
    """Upload the plan's lists (all three for a .plan, the mission for WPL); report lines.

    Raises :class:`gcs_tools.errors.UserError` on the first refused or timed-out list.
    """
    if types is None:
        types = [0, 1, 2] if plan.kind == "plan" else [0]
    report = []
    for mtype in types:
        items = plan.lists()[mtype]
        progress = _Progress("uploading")
        t = run_transfer(link, Upload(target.system, target.component, mtype, items), progress)
        progress.end()
        if t.status is Status.SUCCESS:
            report.append(f"{MISSION_TYPE_NAMES[mtype]}: {len(items)} item(s) uploaded" if items
                          else f"{MISSION_TYPE_NAMES[mtype]}: none in the plan (the vehicle's "
                               "list cleared)")
            continue
        if (t.status is Status.REJECTED and not items
                and t.result == mavlink.MAV_MISSION_UNSUPPORTED):
            report.append(f"{MISSION_TYPE_NAMES[mtype]}: not supported by the vehicle "
                          "(nothing to upload)")
            continue
        raise UserError(t.reason())
    return report


def download_plan(link, target: Target, types=(0, 1, 2)) -> Plan:
    plan = Plan()
    for mtype in types:
        progress = _Progress("downloading")
        t = run_transfer(link, Download(target.system, target.component, mtype), progress)
        progress.end()
        if t.status is Status.SUCCESS:
            plan.lists()[mtype].extend(t.items)
        elif (mtype != 0 and t.status is Status.REJECTED
              and t.result == mavlink.MAV_MISSION_UNSUPPORTED):
            log.info("the vehicle has no %s list", MISSION_TYPE_NAMES[mtype])
        else:
            raise UserError(t.reason())
    plan.home = vehicle_home(link, target)
    return plan


def vehicle_home(link, target: Target, timeout: float = 2.0):
    """(lat, lon, alt AMSL) from HOME_POSITION (asked for with REQUEST_MESSAGE), or None."""
    request = mavlink.MAVLink_command_long_message(
        target.system, target.component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
    for _attempt in range(2):
        link.send(request, target.system)
        deadline = link.clock() + timeout / 2
        while link.clock() < deadline:
            for m in link.recv(0.1):
                if m.get_type() == "HOME_POSITION" and m.get_srcSystem() == target.system:
                    return (m.latitude / 1e7, m.longitude / 1e7, round(m.altitude / 1e3, 3))
    return None


def _cmd_upload(args) -> int:
    try:
        plan = planfile.read_plan_file(args.file)
    except MissionFileError as exc:
        raise UserError(str(exc)) from None
    link, target = connect(args)
    with link:
        for line in upload_plan(link, target, plan):
            print(line)
    return 0


def _cmd_download(args) -> int:
    wanted_plan = args.file.lower().endswith(".plan")
    link, target = connect(args)
    with link:
        plan = download_plan(link, target, (0, 1, 2) if wanted_plan else (0,))
    try:
        kind = planfile.write_plan_file(plan, args.file)
    except ValueError as exc:
        raise UserError(f"cannot write {args.file}: {exc}") from None
    except OSError as exc:
        raise UserError(f"cannot write {args.file}: {exc.strerror}") from None
    extra = (f", {len(plan.fence)} fence and {len(plan.rally)} rally item(s)"
             if kind == "plan" else "")
    print(f"{args.file}: {len(plan.mission)} mission item(s){extra} "
          f"({'.plan' if kind == 'plan' else 'QGC WPL 110'})")
    return 0


def _cmd_clear(args) -> int:
    types = list(TYPES.values()) if args.type == "all" else [TYPES[args.type]]
    link, target = connect(args)
    with link:
        for mtype in types:
            t = run_transfer(link, Clear(target.system, target.component, mtype))
            if t.status is Status.SUCCESS:
                print(f"{MISSION_TYPE_NAMES[mtype]}: cleared")
            elif (args.type == "all" and t.status is Status.REJECTED
                  and t.result == mavlink.MAV_MISSION_UNSUPPORTED):
                print(f"{MISSION_TYPE_NAMES[mtype]}: not supported by the vehicle")
            else:
                raise UserError(t.reason())
    return 0


def register(sub) -> None:
    p = sub.add_parser("mission", help="upload, download or clear a mission (.plan or WPL)",
                       description="Mission, geofence and rally points over the MAVLink mission "
                                   "protocol: QGroundControl .plan files (mission, geoFence, "
                                   "rallyPoints) and QGC WPL 110 text files.")
    msub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    up = msub.add_parser("upload", help="check FILE, then send it to the vehicle",
                         description="Read and check FILE (.plan or QGC WPL 110) completely; "
                                     "a fault names the line or key and nothing is sent. "
                                     "A .plan replaces the vehicle's mission, fence and rally "
                                     "points; a WPL file its mission.")
    up.add_argument("file", metavar="FILE")
    add_connection_arguments(up)
    up.set_defaults(func=_cmd_upload)
    down = msub.add_parser("download", help="read the vehicle's mission into FILE",
                           description="Write the vehicle's mission to FILE: a .plan (with "
                                       "fence, rally points and the home position) if FILE "
                                       "ends in .plan, else QGC WPL 110.")
    down.add_argument("file", metavar="FILE")
    add_connection_arguments(down)
    down.set_defaults(func=_cmd_download)
    clr = msub.add_parser("clear", help="clear the vehicle's mission, fence and rally points")
    clr.add_argument("--type", choices=("all", "mission", "fence", "rally"), default="all")
    add_connection_arguments(clr)
    clr.set_defaults(func=_cmd_clear)
