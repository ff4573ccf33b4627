"""The mission protocol client's state machines on a fake clock: timeouts, retries, NACKs."""

from __future__ import annotations

from pymavlink.dialects.v20 import all as mavlink

from gcs_tools.mission_transfer import (MAX_RETRIES, TIMEOUT_DEFAULT_S, TIMEOUT_ITEM_S, Clear,
                                        Download, Status, Upload, WireItem)

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
ITEMS = [WireItem(3, 16, 0, 0, 0, 0, 502885000 + k, 186773000, 3.0) for k in range(3)]


def request(seq, mtype=0):
    return mavlink.MAVLink_mission_request_int_message(255, 190, seq, mtype)


def ack(result=mavlink.MAV_MISSION_ACCEPTED, mtype=0):
    return mavlink.MAVLink_mission_ack_message(255, 190, result, mtype)


def item_msg(seq, mtype=0):
    return ITEMS[seq].message(255, 190, seq, mtype)


def kinds(msgs):
    return [m.get_type() for m in msgs]


def test_upload_happy_path():
    up = Upload(1, 1, 0, ITEMS)
    out = up.start(0.0)
    assert kinds(out) == ["MISSION_COUNT"] and out[0].count == 3 and out[0].target_system == 1
    for seq in range(3):
        out = up.on_message(request(seq), 0.1 * seq)
        assert kinds(out) == ["MISSION_ITEM_INT"] and out[0].seq == seq
        assert (out[0].x, out[0].command, out[0].mission_type) == (ITEMS[seq].x, 16, 0)
    assert up.on_message(ack(), 0.4) == [] and up.status is Status.SUCCESS


def test_upload_resends_count_then_times_out_after_five_retries():
    up = Upload(1, 1, 0, ITEMS)
    up.start(0.0)
    assert up.on_tick(TIMEOUT_DEFAULT_S - 0.01) == []          # not yet
    t = 0.0
    for retry in range(1, MAX_RETRIES + 1):
        t += TIMEOUT_DEFAULT_S
        out = up.on_tick(t)
        assert kinds(out) == ["MISSION_COUNT"], retry
    t += TIMEOUT_DEFAULT_S
    assert up.on_tick(t) == [] and up.status is Status.TIMEOUT
    assert "no MISSION_REQUEST_INT" in up.reason()


def test_upload_re_requested_item_is_sent_again_and_timer_restarts():
    up = Upload(1, 1, 0, ITEMS)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    up.on_tick(1.0)                                   # nothing: within the timeout
    out = up.on_message(request(0), 1.2)              # the vehicle lost item 0
    assert kinds(out) == ["MISSION_ITEM_INT"] and out[0].seq == 0
    assert up.on_tick(1.2 + TIMEOUT_DEFAULT_S - 0.01) == []
    out = up.on_tick(1.2 + TIMEOUT_DEFAULT_S)         # silence: resend the last item
    assert kinds(out) == ["MISSION_ITEM_INT"] and out[0].seq == 0


def test_upload_rejected_by_the_vehicle():
    up = Upload(1, 1, FENCE, ITEMS)
    up.start(0.0)
    assert up.on_message(request(0, mtype=0), 0.1) == []     # other mission type: not ours
    up.on_message(request(0, FENCE), 0.1)
    up.on_message(ack(mavlink.MAV_MISSION_NO_SPACE, FENCE), 0.2)
    assert up.status is Status.REJECTED and up.result == mavlink.MAV_MISSION_NO_SPACE
    assert "fence upload" in up.reason() and "MAV_MISSION_NO_SPACE" in up.reason()


def test_empty_upload_is_count_zero_then_ack():
    up = Upload(1, 1, 0, [])
    assert up.start(0.0)[0].count == 0
    up.on_message(ack(), 0.1)
    assert up.status is Status.SUCCESS


def test_download_with_a_lost_item():
    dl = Download(1, 1, 0)
    assert kinds(dl.start(0.0)) == ["MISSION_REQUEST_LIST"]
    out = dl.on_message(mavlink.MAVLink_mission_count_message(255, 190, 3, 0), 0.1)
    assert kinds(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    dl.on_message(item_msg(0), 0.15)
    # item 1 is lost: after the item timeout (250 ms) it is requested again
    assert dl.on_tick(0.15 + TIMEOUT_ITEM_S - 0.01) == []
    out = dl.on_tick(0.15 + TIMEOUT_ITEM_S)
    assert kinds(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1
    dl.on_message(item_msg(1), 0.5)
    out = dl.on_message(item_msg(2), 0.6)
    assert kinds(out) == ["MISSION_ACK"] and out[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert dl.status is Status.SUCCESS and dl.items == ITEMS


def test_download_out_of_sequence_item_is_dropped_and_re_requested():
    dl = Download(1, 1, 0)
    dl.start(0.0)
    dl.on_message(mavlink.MAVLink_mission_count_message(255, 190, 3, 0), 0.1)
    out = dl.on_message(item_msg(2), 0.2)             # ahead of seq 0: drop, ask for 0
    assert kinds(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0 and dl.items == []
    assert dl.on_message(item_msg(0), 0.3)[0].seq == 1
    assert dl.on_message(item_msg(0), 0.3) == []      # a duplicate: ignored


def test_download_gives_up_on_items_after_five_retries():
    dl = Download(1, 1, 0)
    dl.start(0.0)
    dl.on_message(mavlink.MAVLink_mission_count_message(255, 190, 2, 0), 0.0)
    t = 0.0
    for _ in range(MAX_RETRIES):
        t += TIMEOUT_ITEM_S
        assert kinds(dl.on_tick(t)) == ["MISSION_REQUEST_INT"]
    dl.on_tick(t + TIMEOUT_ITEM_S)
    assert dl.status is Status.TIMEOUT and "MISSION_ITEM_INT 0" in dl.reason()


def test_download_empty_list_acks_at_once():
    dl = Download(1, 1, 2)
    dl.start(0.0)
    out = dl.on_message(mavlink.MAVLink_mission_count_message(255, 190, 0, 2), 0.1)
    assert kinds(out) == ["MISSION_ACK"] and out[0].mission_type == 2
    assert dl.status is Status.SUCCESS and dl.items == []


def test_clear_retries_then_succeeds():
    c = Clear(1, 1, FENCE)
    assert kinds(c.start(0.0)) == ["MISSION_CLEAR_ALL"]
    assert kinds(c.on_tick(TIMEOUT_DEFAULT_S)) == ["MISSION_CLEAR_ALL"]
    c.on_message(ack(mtype=0), 1.6)                  # an ACK of another type: not ours
    assert not c.done
    c.on_message(ack(mtype=FENCE), 1.7)
    assert c.status is Status.SUCCESS
