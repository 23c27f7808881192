"""Simple Message codec against the REP-I0006 Appendix A bytestreams (shown there big-endian, one 32-bit word
per group; the protocol itself is little-endian here), plus framing refusals and fuzzing."""
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from robot_link import simple_message as SM
from robot_link.protocol import ProtocolError


def words_le(hex_words: str) -> bytes:
    """Appendix A words (big-endian hex) -> the same values little-endian on the wire."""
    return b"".join(struct.pack("<I", int(w, 16)) for w in hex_words.split())


JOINT_TRAJ_PT_A = """00000040 0000000B 00000002 00000000 00000001 A7600000 3EA7CDE8 BF5D9E57 C0490FDB 3F34815F
                     C0490FDB 00000000 00000000 00000000 00000000 3DCCCCCD 40A00000"""
JOINT_POSITION_A = """00000038 0000000A 00000001 00000000 00000000 B81AD9FA B6836312 B7C043F5 B8B81516 B865D055
                      B8B6365E 00000000 00000000 00000000 00000000"""


def test_joint_traj_pt_matches_appendix_a():
    wire = words_le(JOINT_TRAJ_PT_A)
    assert len(wire) == 68 and struct.unpack_from("<i", wire)[0] == 64
    m = SM.decode(wire)
    assert (m.msg_type, m.comm_type, m.reply_code) == (SM.JOINT_TRAJ_PT, SM.SERVICE_REQUEST, 0)
    pt = SM.parse_traj_pt(m)
    assert pt.sequence == 1
    np.testing.assert_allclose(pt.joints[:6], [-0.0, 0.327742815, -0.865697324, -3.141592741, 0.705099046,
                                               -3.141592741], atol=5e-9)
    assert pt.joints[6:] == (0.0,) * 4
    assert pt.velocity == pytest.approx(0.1) and pt.duration == 5.0
    # our encoder produces the same 68 bytes from the same float32 values
    assert SM.traj_pt_request(1, pt.joints, pt.velocity, pt.duration) == wire
    assert SM.traj_pt_request(1, [0, 0, 0, 0, 0, 0], 0.1, 5.0)[:4] == b"\x40\x00\x00\x00"   # little-endian prefix


def test_joint_position_matches_appendix_a():
    wire = words_le(JOINT_POSITION_A)
    assert len(wire) == 60
    m = SM.decode(wire)
    assert (m.msg_type, m.comm_type) == (SM.JOINT_POSITION, SM.TOPIC)
    seq, jd = SM.parse_joint_position(m)
    assert seq == 0
    np.testing.assert_allclose(jd[:6], [-0.000036919, -0.000003916, -0.000022920, -0.000087777, -0.000054792,
                                        -0.000086886], rtol=1e-4)
    assert SM.joint_position(0, jd) == wire


def test_reply_and_constants():
    r = SM.reply(SM.JOINT_TRAJ_PT, SM.SUCCESS)
    assert len(r) == 56 and struct.unpack("<4i", r[:16]) == (52, 11, 3, 1)
    assert (SM.START_TRAJECTORY_DOWNLOAD, SM.START_TRAJECTORY_STREAMING, SM.END_TRAJECTORY,
            SM.STOP_TRAJECTORY) == (-1, -2, -3, -4)
    assert (SM.TOPIC, SM.SERVICE_REQUEST, SM.SERVICE_REPLY, SM.SUCCESS, SM.FAILURE) == (1, 2, 3, 1, 2)
    ext = SM.parse_traj_pt(SM.decode(SM.traj_pt_request(5, [0.1] * 6, 0.5, 0.2, spray=True, section=2)))
    assert ext.joints[SM.SPRAY_SLOT] == 1.0 and ext.joints[SM.SECTION_SLOT] == 2.0


def test_robot_status_wire_order_and_job_extension():
    """ROBOT_STATUS (13, TOPIC): seven int32 in industrial's robot_status.cpp / abb_driver's ROS_messages.sys
    order drives_powered, e_stopped, error_code, in_error, in_motion, mode, motion_possible."""
    st = SM.RobotStatus(drives_powered=1, e_stopped=0, error_code=422, in_error=1, in_motion=0, mode=2,
                        motion_possible=1)
    wire = SM.robot_status(st)
    assert wire == struct.pack("<4i7i", 40, 13, 1, 0, 1, 0, 422, 1, 0, 2, 1)
    assert SM.parse_robot_status(SM.decode(wire)) == st
    assert SM.RobotStatus() == (-1, -1, 0, -1, -1, -1, -1)              # all unknown by default
    with pytest.raises(ProtocolError):
        SM.parse_robot_status(SM.decode(SM.frame(13, 1, 0, b"\x00" * 24)))
    # the job number: dummy_data[7] of a JOINT_TRAJ_PT reply, joint_data[7] of JOINT_POSITION
    r = SM.decode(SM.reply(SM.JOINT_TRAJ_PT, SM.SUCCESS, job=3))
    assert SM.reply_job(r) == 3 and struct.unpack_from("<10f", r.body)[7] == 3.0
    assert SM.reply_job(SM.decode(SM.reply(SM.JOINT_TRAJ_PT, SM.SUCCESS))) == 0          # a standard reply
    assert SM.reply_job(SM.decode(SM.frame(SM.JOINT_TRAJ_PT, SM.SERVICE_REPLY, SM.SUCCESS))) == 0   # no body
    seq, jd = SM.parse_joint_position(SM.decode(SM.joint_position(4, [0.5] * 6, job=2)))
    assert seq == 4 and jd[:6] == (0.5,) * 6 and jd[7] == 2.0 and jd[6] == jd[8] == jd[9] == 0.0


def test_frame_reader_splits_and_refuses_oversize_before_reading():
    a, b = SM.traj_pt_request(0, [0] * 6, 1, 1), SM.reply(11, 1)
    r = SM.FrameReader()
    assert r.feed(a[:10]) == [] and r.room() == 58           # asks only for what the frame still needs
    out = r.feed(a[10:] + b)
    assert [m.msg_type for m in out] == [11, 11] and r.buf == b""
    for n in (2 ** 31 - 1, 1000, 257, 11, -5):
        with pytest.raises(ProtocolError) as e:
            SM.FrameReader().feed(struct.pack("<i", n))          # only the prefix: no body is awaited or allocated
        assert e.value.code == 413
    with pytest.raises(ProtocolError):
        SM.decode(struct.pack("<4i", 12, 11, 7, 0))              # invalid comm_type
    with pytest.raises(ProtocolError):
        SM.parse_traj_pt(SM.decode(SM.frame(11, 2, 0, b"\x00" * 8)))   # short body


@settings(max_examples=300, deadline=200)
@given(st.binary(max_size=300))
def test_fuzzed_bytes_never_crash(data):
    r = SM.FrameReader()
    try:
        msgs = r.feed(data)
    except ProtocolError:
        return
    assert len(r.buf) <= 4 + SM.MAX_LENGTH
    for m in msgs:
        if m.msg_type == SM.JOINT_TRAJ_PT:
            try:
                SM.parse_traj_pt(m)
            except ProtocolError:
                pass
