"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html).

Off by default; ``--signing-key FILE`` turns it on for the ground-station
links (the HIL link to the plant is a private wire and stays unsigned).  The
key file holds the 32-byte secret as raw bytes or as 64 hexadecimal digits,
or else a passphrase whose SHA-256 is the key (what MAVProxy's ``signing
setup`` and QGroundControl derive from a passphrase).

With a key every frame we send is signed, and an incoming frame is accepted
only if

- it is signed (unsigned frames are dropped and counted, RADIO_STATUS
  excepted: radios inject it unsigned), and
- its signature is right, and only *then*
- its timestamp is newer than the last one of its stream (link id, system,
  component), or, for a stream not seen yet, at most one minute older than
  our timestamp, and
- its timestamp is at most :data:`FUTURE_MARGIN` (30 s) ahead of our own
  signing clock (the wall clock in signing units).  A validly signed frame
  dated further ahead (a ground station with a wrong clock, or a frame built to
  do harm) is refused and moves nothing: had it moved our timestamp, every new
  stream (a restarted ground station) would have been refused as stale.  With
  our timestamp never more than 30 s ahead of the wall clock, a new stream
  dated up to 30 s behind the wall clock is still taken.

The order matters.  pymavlink's own check records the stream's timestamp
before it compares the signature, so one forged frame with a far-future
timestamp and the real ground station's (link id, system, component) would
make every later genuine frame look like a replay and lock that ground
station out.  :class:`SigningVerifier` therefore verifies the signature first
and lets only verified frames move any timestamp; pymavlink's parser runs
without the key and is used for framing only.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import time
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

log = logging.getLogger(__name__)

EPOCH_2015_S = 1420070400          # signing timestamps count 10 us units from 2015-01-01
NEW_STREAM_WINDOW = 6_000_000      # one minute, in 10 us units
FUTURE_MARGIN = 3_000_000          # 30 s, in 10 us units: half the new-stream window
ALLOWED_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
MAX_STREAMS = 4096


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key of a key file (raw, hex, or a passphrase)."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"signing key file {path}: {exc.strerror}") from None
    if len(raw) == 32:
        return raw
    text = raw.decode("utf-8", "replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError(f"signing key file {path} is empty")
    return hashlib.sha256(text.encode("utf-8")).digest()


def now_timestamp() -> int:
    return int((time.time() - EPOCH_2015_S) * 1e5)


class SigningVerifier:
    """Accepts or rejects incoming frames; keeps the streams' timestamps."""

    def __init__(self, key: bytes):
        if len(key) != 32:
            raise ValueError("a MAVLink signing key has 32 bytes")
        self.key = bytes(key)
        self.streams: dict[tuple, int] = {}
        self.timestamp = now_timestamp()
        self.counts = {"unsigned": 0, "bad_signature": 0, "replay": 0, "stale": 0, "future": 0,
                       "ok": 0}
        self.clock = now_timestamp        # our signing clock (injected in tests)

    def check(self, msg) -> str | None:
        """None if ``msg`` is accepted, else the reason it is rejected."""
        buf = msg.get_msgbuf()
        signed = buf[0] == mavlink.PROTOCOL_MARKER_V2 and buf[2] & mavlink.MAVLINK_IFLAG_SIGNED
        if not signed:
            if msg.get_msgId() in ALLOWED_UNSIGNED:
                return None
            return self._reject("unsigned")
        if len(buf) < mavlink.HEADER_LEN_V2 + 2 + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN:
            return self._reject("bad_signature")
        sig = hashlib.sha256(self.key + bytes(buf[:-6])).digest()[:6]
        if not hmac.compare_digest(sig, bytes(buf[-6:])):
            return self._reject("bad_signature")     # nothing recorded from a forged frame
        link_id = buf[-13]
        ts = int.from_bytes(bytes(buf[-12:-6]), "little")
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        if ts > self.clock() + FUTURE_MARGIN:
            return self._reject("future")            # nothing recorded: the clock stays
        last = self.streams.get(stream)
        if last is not None and ts <= last:
            return self._reject("replay")
        if last is None and ts + NEW_STREAM_WINDOW < self.timestamp:
            return self._reject("stale")
        if last is None and len(self.streams) >= MAX_STREAMS:
            self.streams.pop(next(iter(self.streams)))
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        self.counts["ok"] += 1
        return None

    def _reject(self, reason: str) -> str:
        self.counts[reason] += 1
        return reason

    def sign_outgoing(self, mav, link_id: int) -> None:
        """Make ``mav`` (a pymavlink MAVLink used for sending) sign with our key."""
        mav.signing.secret_key = self.key
        mav.signing.link_id = link_id & 0xFF
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = max(self.timestamp, now_timestamp())

    def refresh(self, mav) -> None:
        """Keep our outgoing timestamp at least the wall clock and the newest accepted."""
        mav.signing.timestamp = max(mav.signing.timestamp, self.timestamp, now_timestamp())
