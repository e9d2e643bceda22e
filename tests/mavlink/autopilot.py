#!/usr/bin/env python3
"""A MAVLink autopilot no one here wrote (pymavlink) drives `yopo link-peer --protocol mavlink`.

It plays a PX4-like autopilot over UDP on localhost: HEARTBEAT at 1 Hz, ODOMETRY at 50 Hz
(local NED, velocity in the FRD body frame, as PX4 streams it) and a goal from a ground
station (SET_POSITION_TARGET_LOCAL_NED addressed to the companion, system 1 component 191).
The vehicle follows the setpoints it receives exactly (position, velocity, yaw). Two legs: facing
north with the goal 20 m north, then facing east with the goal 20 m east.

Checks, after the run:
- pymavlink parses every frame from the companion (CRC with CRC_EXTRA, MAVLink 2);
- the companion's HEARTBEAT says MAV_TYPE_ONBOARD_CONTROLLER;
- setpoints arrive at the configured 50 Hz (mean rate within 40-60 Hz);
- every setpoint equals, bit for bit after f32 rounding, what the companion logged from the
  core's Plan::sample, and its position and velocity equal an independent rotation here of
  the plan's body-frame sample by the pose it was made from (1e-3 m, 1e-3 m/s);
- each leg moves the vehicle towards its goal in NED (north, then east): the signs;
- a goal addressed to another component is ignored (the vehicle never turns towards it).

With `--key HEX` (64 hex digits) both ends sign: every frame this side sends is signed with
the key (pymavlink's MAVLink 2 signing), every frame from the companion must carry a signature
pymavlink verifies with it, and once a second an attacker without the key sends the companion
a goal at (-50, -50) unsigned and another signed with a wrong key, and replays an old signed
ODOMETRY frame; the vehicle must never turn towards that goal.

Usage:
  tests/mavlink/autopilot.py [--key HEX] YOPO [ARGS...]        starts `YOPO link-peer --protocol
                                                               mavlink` itself
  tests/mavlink/autopilot.py [--key HEX] --port P --log FILE   a companion already serves udp
                                                               127.0.0.1:P and logs to FILE
                                                               (tests/tests/mavlink_pymavlink.rs)
"""
import json
import math
import socket
import struct
import subprocess
import sys
import tempfile
import time

from pymavlink.dialects.v20 import common as mavlink2

PERIOD = 0.02  # ODOMETRY at 50 Hz
LEG_S = 4.0
# How long the companion serves: both legs and a margin (its own --duration-s).
DURATION_S = 2 * LEG_S + 1.5


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def rotate(q, v):
    """v rotated by the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx = 2 * (y * vz - z * vy)
    ty = 2 * (z * vx - x * vz)
    tz = 2 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def yaw_quat(yaw):
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def sign(mav, key, outgoing):
    """MAVLink 2 signing on a pymavlink MAVLink object (what mavutil's setup_signing does)."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = outgoing
    mav.signing.link_id = 1
    # 10 us units since 2015-01-01 00:00:00 UTC.
    mav.signing.timestamp = int((time.time() - 1420070400) * 100000)


class Link:
    def __init__(self, port, key=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(self, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = False
        self.rx = mavlink2.MAVLink(None)
        self.last = b""
        self.key = key
        if key is not None:
            sign(self.mav, key, outgoing=True)
            # The receiving side verifies every frame: a bad or missing signature raises.
            sign(self.rx, key, outgoing=False)
            # The attacker: the ground station's ids, no key or the wrong one.
            self.unsigned = mavlink2.MAVLink(self, srcSystem=255, srcComponent=190)
            self.wrong = mavlink2.MAVLink(self, srcSystem=255, srcComponent=190)
            sign(self.wrong, bytes(32), outgoing=True)

    def write(self, buf):
        self.last = bytes(buf)
        self.sock.sendto(buf, self.addr)

    def as_(self, system, component):
        self.mav.srcSystem, self.mav.srcComponent = system, component

    def recv(self):
        out = []
        while True:
            try:
                data, _ = self.sock.recvfrom(4096)
            except BlockingIOError:
                return out
            # parse_buffer raises on a bad CRC or an unknown frame: the check of every frame.
            msgs = self.rx.parse_buffer(data)
            assert msgs, f"pymavlink parsed nothing from {data.hex()}"
            out.extend((time.monotonic(), m) for m in msgs)


def main():
    args = sys.argv[1:]
    key = None
    if args[:1] == ["--key"]:
        key = bytes.fromhex(args[1])
        assert len(key) == 32, "--key: 64 hex digits"
        args = args[2:]
    assert args, __doc__
    duration = DURATION_S
    if args[0] == "--port":
        port, log = int(args[1]), args[3]
        companion = None
    else:
        signing = []
        if key is not None:
            keyfile = tempfile.NamedTemporaryFile("w", suffix=".key", delete=False)
            keyfile.write(key.hex())
            keyfile.close()
            signing = ["--signing-key-file", keyfile.name]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        log = tempfile.NamedTemporaryFile(suffix=".jsonl", delete=False).name
        companion = subprocess.Popen(
            args
            + [
                "link-peer", "--role", "planner", "--protocol", "mavlink",
                "--addr", f"127.0.0.1:{port}", "--blob", "weights/compact.blob",
                "--speed", "3", "--duration-s", str(duration), "--log", log,
            ]
            + signing
        )
    link = Link(port, key)
    old_odometry = None
    spoofs = 0
    pos, vel, yaw = [0.0, 0.0, -2.0], [0.0, 0.0, 0.0], 0.0
    got = []
    t0 = time.monotonic()
    goal = (20.0, 0.0, -2.0)
    last_hb = -1.0
    leg = 0
    while time.monotonic() - t0 < duration - 0.5:
        now = time.monotonic() - t0
        if leg == 0 and now > LEG_S:
            # Second leg: turn east, goal 20 m east of here.
            leg = 1
            yaw = math.pi / 2
            goal = (pos[0], pos[1] + 20.0, -2.0)
            last_hb = -1.0
        if now - last_hb >= 1.0:
            last_hb = now
            link.as_(1, 1)
            link.mav.heartbeat_send(
                mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_ACTIVE
            )
            # The ground station's goal, and a spoof addressed to another component.
            link.as_(255, 190)
            mask = 0b0000_1111_1111_1000  # position only
            link.mav.set_position_target_local_ned_send(
                0, 1, 191, mavlink2.MAV_FRAME_LOCAL_NED, mask, *goal, 0, 0, 0, 0, 0, 0, 0, 0
            )
            link.mav.set_position_target_local_ned_send(
                0, 1, 42, mavlink2.MAV_FRAME_LOCAL_NED, mask, -50.0, -50.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
            if key is not None:
                # A spoofed goal for the planner itself: unsigned, then signed with a wrong
                # key; and an old estimate replayed.
                for spoofer in (link.unsigned, link.wrong):
                    spoofer.set_position_target_local_ned_send(
                        0, 1, 191, mavlink2.MAV_FRAME_LOCAL_NED, mask, -50.0, -50.0, -2.0,
                        0, 0, 0, 0, 0, 0, 0, 0,
                    )
                    spoofs += 1
                if old_odometry is not None and now > 1.5:
                    link.write(old_odometry)
        link.as_(1, 1)
        q = yaw_quat(yaw)
        # Velocity in the FRD body frame (PX4's ODOMETRY): rotate NED by the inverse attitude.
        qi = (q[0], -q[1], -q[2], -q[3])
        vb = rotate(qi, vel)
        link.mav.odometry_send(
            int(now * 1e6), mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
            pos[0], pos[1], pos[2], q, vb[0], vb[1], vb[2], 0, 0, 0,
            [math.nan] + [0.0] * 20, [math.nan] + [0.0] * 20,
        )
        if old_odometry is None:
            old_odometry = link.last
        time.sleep(PERIOD)
        for at, m in link.recv():
            got.append((at, m))
            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                pos = [m.x, m.y, m.z]
                vel = [m.vx, m.vy, m.vz]
                yaw = m.yaw
    if companion is not None:
        companion.wait(timeout=30)
        assert companion.returncode == 0, f"companion exited {companion.returncode}"
    else:
        # The companion's log is complete once it stops serving.
        time.sleep(1.0)

    hbs = [m for _, m in got if m.get_type() == "HEARTBEAT"]
    sps = [(at, m) for at, m in got if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert hbs and all(h.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER for h in hbs), hbs
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 191 for _, m in got)
    assert len(sps) > 100, f"{len(sps)} setpoints"
    span = sps[-1][0] - sps[0][0]
    rate = (len(sps) - 1) / span
    assert 40.0 <= rate <= 60.0, f"setpoint rate {rate:.1f} Hz"

    # The companion runs on after this end stops listening: match what arrived by its time.
    # Keyed by time and MAVLink sequence: two setpoints can share a millisecond.
    logged = {(l["time_boot_ms"], l["mav_seq"]): l for l in map(json.loads, open(log))}
    worst = 0.0
    for _, m in sps:
        l = logged[(m.time_boot_ms, m.get_seq())]
        for field, name in [((m.x, m.y, m.z), "position"), ((m.vx, m.vy, m.vz), "velocity")]:
            assert all(a == f32(b) for a, b in zip(field, l[name])), (field, l[name])
        assert m.yaw == f32(l["yaw"])
        assert (m.target_system, m.target_component) == (1, 1)
        assert m.coordinate_frame == mavlink2.MAV_FRAME_LOCAL_NED
        if l["hold"]:
            continue
        q = l["origin_q"]
        frd = lambda v: (v[0], -v[1], -v[2])
        p = rotate(q, frd(l["body_p"]))
        want_p = [o + d for o, d in zip(l["origin_p"], p)]
        want_v = rotate(q, frd(l["body_v"]))
        err = max(max(abs(a - b) for a, b in zip((m.x, m.y, m.z), want_p)),
                  max(abs(a - b) for a, b in zip((m.vx, m.vy, m.vz), want_v)))
        worst = max(worst, err)
        assert err < 1e-3, (l, m)

    # Signs: north on the first leg, east on the second (and the spoofed goal at (-50, -50)
    # never pulled the vehicle south-west).
    t_leg = t0 + LEG_S
    first = [m for at, m in sps if at < t_leg]
    second = [m for at, m in sps if at >= t_leg + 0.5]
    assert first and second
    dn = first[-1].x - first[0].x
    de = second[-1].y - second[0].y
    assert dn > 1.0 and abs(first[-1].y - first[0].y) < dn, f"leg 1 moved {dn:.2f} m north"
    assert de > 1.0, f"leg 2 moved {de:.2f} m east"
    signed = ""
    if key is not None:
        sig = link.rx.signing
        assert sig.goodsig_count == len(got), (sig.goodsig_count, len(got))
        assert sig.badsig_count == 0 and sig.unsigned_count == 0, (sig.badsig_count, sig.unsigned_count)
        assert spoofs >= 8, spoofs
        signed = (
            f"; signed: all {sig.goodsig_count} frames verified with the key, "
            f"{spoofs} spoofed goals sent and never followed"
        )
    print(
        f"pymavlink autopilot: {len(got)} frames parsed, {len(hbs)} heartbeats "
        f"(MAV_TYPE_ONBOARD_CONTROLLER), {len(sps)} setpoints at {rate:.1f} Hz, all equal to the "
        f"core's samples (independent NED rotation within {worst:.1e}); leg 1 {dn:.1f} m north, "
        f"leg 2 {de:.1f} m east{signed}"
    )


if __name__ == "__main__":
    main()
