#!/usr/bin/python3
"""Writes tests/data/dtrack_session.{pcap,tum,json}: a constructed DTrack
ASCII stream in a libpcap capture, and what a correct decoder must make of it.

Provenance: constructed, not recorded from a device. The datagrams follow the
DTrack2 manual's ASCII output format (Appendix B) as quoted in
shared/data/dtrack/EXAMPLES.md: CR LF line ends, `fr` first, `ts` seconds since
UTC midnight, `6d` bodies [id qu][x y z eta theta phi][b0..b8] with the matrix
column-wise and R = Rx(phi) Ry(theta) Rz(eta). The capture file layout is
written here by hand (pcap header, Ethernet II, IPv4 with header checksum, UDP
with checksum), independently of drivers/pcapfile.c, so that the C reader is
checked against a second implementation. Expected outputs (the .tum and the
counts in the .json) are computed here from the generator's own state, not by
the C decoder. The .tum holds the exact poses (quaternions from the
generating axis and angle); the datagrams carry them rounded as DTrack prints
them (0.001 mm, 6 decimals per matrix element).

Stream: 300 frames at 150 Hz from 23:59:58.5 UTC (crosses midnight at frame
225), smARTtrack-like sender 192.168.10.20:50105 -> 192.168.10.1:5000.
Body 0 (the endoscope target) moves and rotates about changing axes; body 3 (a
reference) is static. Injected faults, each counted by the decoder:
  frame 50 sent twice (duplicate), frame 120 has a 6d block with 8 matrix
  elements (malformed: dropped), frames 100-109 lack body 0 (occluded),
  frame 200 repeats the ts of frame 199 (not increasing), an ARP packet and a
  TCP segment in between (skipped packets), `6dcal 2` and `gl` (unknown) lines.
Run: python3 tests/data/dtrack_make.py (fixed seed; output is deterministic).
"""
import json
import math
import os
import random
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
N, RATE, T0 = 300, 150.0, 86398.5
EPOCH_MIDNIGHT = 1765584000  # 2025-12-13 00:00:00 UTC, the capture's date


def csum(b):
    if len(b) % 2:
        b += b"\0"
    s = sum(struct.unpack("!%dH" % (len(b) // 2), b))
    while s >> 16:
        s = (s & 0xFFFF) + (s >> 16)
    return (~s) & 0xFFFF


def ip4(a):
    return bytes(int(x) for x in a.split("."))


def udp_frame(payload, ident, src="192.168.10.20", dst="192.168.10.1", sport=50105, dport=5000):
    ulen = 8 + len(payload)
    pseudo = ip4(src) + ip4(dst) + struct.pack("!BBH", 0, 17, ulen)
    u = struct.pack("!HHHH", sport, dport, ulen, 0) + payload
    c = csum(pseudo + u) or 0xFFFF
    u = u[:6] + struct.pack("!H", c) + u[8:]
    h = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + ulen, ident, 0x4000, 64, 17, 0, ip4(src), ip4(dst))
    h = h[:10] + struct.pack("!H", csum(h)) + h[12:]
    eth = bytes.fromhex("001122334455") + bytes.fromhex("0002c7aabbcc") + b"\x08\x00"
    return eth + h + u


def arp_frame():
    eth = b"\xff" * 6 + bytes.fromhex("0002c7aabbcc") + b"\x08\x06"
    return eth + struct.pack("!HHBBH", 1, 0x0800, 6, 4, 1) + b"\0" * 20


def tcp_frame():
    h = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 40, 7, 0x4000, 64, 6, 0, ip4("192.168.10.5"), ip4("192.168.10.1"))
    h = h[:10] + struct.pack("!H", csum(h)) + h[12:]
    eth = bytes.fromhex("001122334455") + bytes.fromhex("0002c7aabbcd") + b"\x08\x00"
    return eth + h + b"\0" * 20


def rot(axis, ang):
    x, y, z = axis
    c, s, C = math.cos(ang), math.sin(ang), 1 - math.cos(ang)
    return [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]


def angles(R):
    eta = math.degrees(math.atan2(-R[0][1], R[0][0]))
    theta = math.degrees(math.asin(max(-1.0, min(1.0, R[0][2]))))
    phi = math.degrees(math.atan2(-R[1][2], R[2][2]))
    return eta, theta, phi


def body_block(bid, q, pos, R):
    eta, theta, phi = angles(R)
    b = [R[row][col] for col in range(3) for row in range(3)]  # column-wise
    return "[%d %.3f][%.3f %.3f %.3f %.4f %.4f %.4f][%s]" % (
        bid, q, pos[0], pos[1], pos[2], eta, theta, phi, " ".join("%.6f" % v for v in b))


def main():
    rnd = random.Random(20261212)
    packets, tum = [], []
    expect = dict(datagrams=0, frames=0, poses_written=0, frames_without_body=0, bad=0,
                  unknown_lines=0, duplicates_dropped=0, not_increasing_dropped=0,
                  skipped_packets=2, midnight_wraps=1, body=0, bodies=[0, 3])
    last_ts = None
    ref_R = rot((0.0, 0.0, 1.0), 0.3)
    for i in range(N):
        ts = (T0 + i / RATE) % 86400.0
        if i == 200:
            ts = (T0 + 199 / RATE) % 86400.0
        tsp = "%.6f" % ts
        t = i / RATE
        axis = (math.cos(t), math.sin(t), 0.5)
        n = math.sqrt(sum(a * a for a in axis))
        unit = tuple(a / n for a in axis)
        ang = 0.4 * math.sin(2 * t) + 0.05 * rnd.uniform(-1, 1)
        R = rot(unit, ang)
        pos = (100 * math.sin(t) + rnd.uniform(-0.05, 0.05), -50 + 30 * t, 1200.0 + 5 * math.cos(3 * t))
        qual = 0.5 + 0.5 * rnd.random()
        bodies = []
        if not (100 <= i <= 109):
            bodies.append(body_block(0, qual, pos, R))
        bodies.append(body_block(3, 1.0, (250.0, 10.0, 1500.0), ref_R))
        if i == 120:
            bodies[0] = bodies[0].rsplit(" ", 1)[0] + "]"  # 8 matrix elements
        lines = ["fr %d" % (40000 + i), "ts " + tsp]
        unknown = 0
        if i % 50 == 0:
            lines.append("6dcal 2")
        lines.append("6d %d %s" % (len(bodies), " ".join(bodies)))
        if i % 30 == 0:
            lines.append("gl 1 [0 1.000 2 0][1 2 3][1 0 0 0 1 0 0 0 1]")
            unknown = 1
        payload = ("\r\n".join(lines) + "\r\n").encode()
        stamp = EPOCH_MIDNIGHT - 86400 + T0 + i / RATE + 0.0012 + 0.0003 * rnd.random()
        packets.append((stamp, udp_frame(payload, i)))
        expect["datagrams"] += 1
        if i == 120:
            expect["bad"] += 1
            continue
        expect["frames"] += 1
        expect["unknown_lines"] += unknown
        if 100 <= i <= 109:
            expect["frames_without_body"] += 1
            continue
        uts = float(tsp) + (86400.0 if float(tsp) < 43200 else 0.0)
        if last_ts is not None and not uts > last_ts:
            expect["not_increasing_dropped"] += 1
            continue
        last_ts = uts
        # the exact rotation (the decoder sees it rounded to 6 decimals)
        sgn = 1.0 if math.cos(ang / 2) >= 0 else -1.0
        w = sgn * math.cos(ang / 2)
        x, y, z = (sgn * math.sin(ang / 2) * a for a in unit)
        tum.append((uts, [round(p, 3) / 1000 for p in pos], [x, y, z, w]))
        expect["poses_written"] += 1
        if i == 50:
            packets.append((stamp + 0.0001, udp_frame(payload, 1000 + i)))
            expect["datagrams"] += 1
            expect["duplicates_dropped"] += 1
        if i == 70:
            packets.append((stamp + 0.0002, arp_frame()))
        if i == 71:
            packets.append((stamp + 0.0002, tcp_frame()))
    expect["first_ts"] = tum[0][0]
    expect["last_ts"] = tum[-1][0]
    with open(os.path.join(HERE, "dtrack_session.pcap"), "wb") as f:
        f.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 262144, 1))
        for stamp, data in packets:
            sec = int(stamp)
            usec = int(round((stamp - sec) * 1e6))
            f.write(struct.pack("<IIII", sec, usec, len(data), len(data)) + data)
    with open(os.path.join(HERE, "dtrack_session.tum"), "w") as f:
        f.write("# expected decode of dtrack_session.pcap (body 0), written by dtrack_make.py\n")
        f.write("# timestamp tx ty tz qx qy qz qw (tracker clock unwrapped, s; metres)\n")
        for ts, p, q in tum:
            f.write("%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n" % (ts, *p, *q))
    with open(os.path.join(HERE, "dtrack_session.json"), "w") as f:
        json.dump(expect, f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main()
