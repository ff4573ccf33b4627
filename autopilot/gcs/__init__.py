"""The autopilot's MAVLink face toward ground stations (QGroundControl, MAVSDK, MAVProxy,
pymavlink), PX4 SITL style.  One module per microservice, each a state machine on an
injected clock:

==================  ==========================================================
module              service
==================  ==========================================================
``links``           the UDP links (14550/18570+i and 14540+i/14580+i), peers
``signing``         MAVLink 2 signing (off unless ``--signing-key``)
``tlog``            the ``.tlog`` of everything exchanged with ground stations
``router``          routing between links; the tap on the HIL link
``heartbeat``       ground-station presence, datalink/RC/offboard loss, TIMESYNC
``commands``        COMMAND_LONG/COMMAND_INT -> COMMAND_ACK
``params``          the typed parameter registry and the PARAM protocol
``missions``        mission, fence and rally transfer, current item, progress
``telemetry``       the streams, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE
``modes``           standard modes, DO_SET_MODE, SET_MODE
``identity``        HEARTBEAT identity and the custom_mode encodings
``guided``          MANUAL_CONTROL, offboard setpoints, DO_REPOSITION
``face``            all of it wired to one Autopilot (:class:`GcsFace`)
==================  ==========================================================

:func:`attach` builds the face for an Autopilot from the command line options.
"""

from __future__ import annotations

import os
from pathlib import Path

from .face import GcsConfig, GcsFace

__all__ = ["GcsConfig", "GcsFace", "attach"]


def default_gcs_port() -> int:
    """Where the ground-station link sends without ``--gcs-port``: $QUADSITL_GCS_PORT,
    else 14550 (where QGroundControl listens).  A test suite points it at a port of its
    own, so that its vehicles never reach a ground station the user has open."""
    raw = os.environ.get("QUADSITL_GCS_PORT", "").strip()
    if not raw:
        return 14550
    try:
        return int(raw)
    except ValueError:
        raise ValueError(f"QUADSITL_GCS_PORT={raw!r}: a UDP port is 1..65535") from None


def attach(ap, args) -> GcsFace:
    """The face for ``ap``, configured by ``quadsitl autopilot``'s options."""
    from .signing import load_key
    # getattr on the command line's options (not the vehicle): a caller's own Namespace may
    # leave out the face's options, which then take GcsConfig's defaults
    gcs_port = getattr(args, "gcs_port", None) or default_gcs_port()
    if not 1 <= gcs_port <= 65535:
        raise ValueError(f"--gcs-port {gcs_port}: a UDP port is 1..65535")
    key = load_key(args.signing_key) if getattr(args, "signing_key", None) else None
    cfg = GcsConfig(instance=args.instance, identity=getattr(args, "identity", "px4"),
                    bind_host=getattr(args, "gcs_bind", "127.0.0.1"), signing_key=key,
                    run_dir=Path(args.run_dir) if getattr(args, "run_dir", None) else None,
                    state_dir=getattr(args, "state_dir", None),
                    gcs_remote_port=gcs_port)
    return GcsFace(ap, cfg)
