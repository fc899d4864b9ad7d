#!/usr/bin/python3
"""Writes tests/data/ndi_session.{txt,tum,json}: a serial conversation with an
NDI Polaris-class system in the project's recording format (tracker.ndi, see
drivers/ndi.h and the README), and what a correct decoder makes of it.

Provenance: constructed, not recorded from a device. Commands and replies are
built from the reply formats of the NDI Combined API guide as implemented by
the public ndicapi library (PlusToolkit/ndicapi): CRC-16/ARC on every command
and reply ("RESETBE6F" after a serial break, "OKAYA896"), PHSR lists of
handle + 3-hex status, TX option 0001 replies (handle, Q0..Qz sign+5 digits
/1e4, Tx..Tz sign+6 digits /100 mm, error sign+5 digits /1e4, port status and
frame number 8 hex each, LF per handle, 4-hex system status). The CRC and the
number formatting are implemented here independently of drivers/ndi.c.

The same file is the script of the fake device in tests/test_ndi.c: it waits
for each '>' command, answers with the '<' lines that follow, treats '! break'
as the host's serial break and performs '! unplug' (closes the pty; a new one
appears under the same symlink). '! baud' lines are the host's own rate
changes (ignored by the fake). Frame rate 60 Hz; two tools (handles 01, 02).

Session: break, RESET, INIT, COMM 115200, PHSR/PINIT/PENA for both, TSTART,
then 40 TX polls (tool 02 MISSING now and then, every 8th poll repeats the
previous frame number, poll 25 answered with a corrupted CRC and re-sent);
then the device resets by itself in the middle of polling (answers a TX with
RESET); full re-init in which PINIT:03 of a third, faulty port fails with
ERROR0D; 20 polls with the frame counter restarted; the cable is pulled;
after it is back: break, re-init, 20 more polls.
Run: python3 tests/data/ndi_make.py (deterministic).
"""
import json
import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
HZ = 60.0


def crc16(s):
    c = 0
    for ch in s.encode("latin-1"):
        c ^= ch
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
    return c


def cmd(text):
    return text + "%04X" % crc16(text)


def reply(text):
    return text + "%04X" % crc16(text)


def fixed(v, scale, digits):
    iv = int(round(v * scale))
    return ("-" if iv < 0 else "+") + "%0*d" % (digits, abs(iv))


def pose(k):
    """Tool 1's pose at global poll k: rotation about a tilting axis."""
    t = k / HZ
    ax = (math.cos(0.7 * t), math.sin(0.7 * t), 0.8)
    n = math.sqrt(sum(a * a for a in ax))
    ang = 0.6 * math.sin(1.3 * t) + 0.2
    q = [math.cos(ang / 2)] + [math.sin(ang / 2) * a / n for a in ax]
    p = [-120.0 + 40 * math.sin(t), 35.5 + 20 * t, -1750.0 + 15 * math.cos(2 * t)]
    return q, p


class Script:
    def __init__(self):
        self.lines, self.t = [], 0.0

    def add(self, d, text, dt=0.002):
        self.t += dt
        esc = ""
        for ch in text:
            c = ord(ch)
            if ch == "\\":
                esc += "\\\\"
            elif ch == "\n":
                esc += "\\n"
            elif ch == "\r":
                esc += "\\r"
            elif c < 0x20 or c > 0x7E:
                esc += "\\x%02X" % c
            else:
                esc += ch
        self.lines.append("%.9f %s %s" % (self.t, d, esc))

    def exchange(self, c, *replies):
        self.add(">", cmd(c))
        for r in replies:
            self.add("<", r)


def init(s, handles, bad=()):
    s.exchange("INIT:", reply("OKAY"))
    s.exchange("COMM:50000", reply("OKAY"))
    s.add("!", "baud 115200")
    s.exchange("PHSR:02", reply("%02X" % len(handles) + "".join("%02X001" % h for h in handles)))
    for h in handles:
        s.exchange("PINIT:%02X" % h, reply("ERROR0D") if h in bad else reply("OKAY"))
    good = [h for h in handles if h not in bad]
    s.exchange("PHSR:03", reply("%02X" % len(good) + "".join("%02X011" % h for h in good)))
    for h in good:
        s.exchange("PENA:%02XD" % h, reply("OKAY"))
    s.exchange("TSTART:", reply("OKAY"))


def tx_reply(k, frame, missing2):
    q, p = pose(k)
    body = "02"
    body += "01" + "".join(fixed(v, 1e4, 5) for v in q) + "".join(fixed(v, 1e2, 6) for v in p)
    body += fixed(0.1234, 1e4, 5) + "%08X%08X\n" % (0x31, frame)
    if missing2:
        body += "02MISSING%08X%08X\n" % (0x31 | 0x40, frame)
    else:
        body += "02+10000+00000+00000+00000+012345-000500-150000+00800%08X%08X\n" % (0x31, frame)
    body += "0000"
    return reply(body)


def main():
    s = Script()
    truth, expect = [], dict(datagrams=0, frames=0, poses_written=0, frames_without_body=0,
                             bad=0, driver_bad=0, duplicates_dropped=0, device_resets=2, body=1)
    k = 0  # global poll index (pose clock)

    def polls(count, frame0, epoch, corrupt_at=None):
        nonlocal k
        frame = frame0
        for i in range(count):
            dup = i > 0 and i % 8 == 0
            if not dup:
                frame += 1
                k += 1
            r = tx_reply(k, frame, missing2=(i % 5 == 3))
            if i == corrupt_at:
                s.exchange("TX:0001", r[:-4] + ("%04X" % (crc16(r[:-4]) ^ 0x0100)))
                expect["datagrams"] += 1
                expect["bad"] += 1
            s.exchange("TX:0001", r)
            t_reply = s.t
            s.t += 1.0 / HZ - 0.004
            expect["datagrams"] += 1
            if dup:
                expect["duplicates_dropped"] += 1
                continue
            expect["frames"] += 1
            q, p = pose(k)
            qr = [round(v * 1e4) / 1e4 for v in q]
            n = math.sqrt(sum(v * v for v in qr))
            truth.append((epoch + frame / HZ, [round(v * 100) / 100 / 1000 for v in p],
                          [qr[1] / n, qr[2] / n, qr[3] / n, qr[0] / n], t_reply))
        return frame

    s.add("!", "break")
    s.add("<", reply("RESET"), dt=0.3)
    init(s, [1, 2])
    last = polls(40, 1000, 0.0, corrupt_at=25)
    # the device resets by itself while being polled
    s.exchange("TX:0001", reply("RESET"))
    # decoder: the new epoch continues the device clock by the host time elapsed
    t_last = truth[-1][3]
    init(s, [1, 2, 3], bad=(3,))
    expect["driver_bad"] = expect["bad"] + 1  # the live driver also counts ERROR0D
    first_reply_t = s.t + 0.004  # the next TX reply's host time (see exchange timing)
    epoch = truth[-1][0] + (first_reply_t - t_last) - 1 / HZ
    last = polls(20, 0, epoch)
    # cable pulled after a TX command; plugged back later
    s.add(">", cmd("TX:0001"))
    s.add("!", "unplug")
    s.add("!", "replug", dt=0.5)
    s.add("!", "break")
    s.add("<", reply("RESET"), dt=0.3)
    t_last = truth[-1][3]
    init(s, [1, 2])
    first_reply_t = s.t + 0.004
    epoch = truth[-1][0] + (first_reply_t - t_last) - 1 / HZ
    polls(20, 0, epoch)
    expect["poses_written"] = len(truth)
    expect["first_ts"] = round(truth[0][0], 6)
    expect["last_ts"] = round(truth[-1][0], 6)
    with open(os.path.join(HERE, "ndi_session.txt"), "w") as f:
        f.write(__doc__.replace("\n", "\n# ").join(["# ", "\n"]))
        f.write("# frame_hz 60\n")
        f.write("\n".join(s.lines) + "\n")
    with open(os.path.join(HERE, "ndi_session.tum"), "w") as f:
        f.write("# expected decode of ndi_session.txt (handle 1), written by ndi_make.py\n")
        f.write("# timestamp tx ty tz qx qy qz qw (device clock: frame / 60 Hz, s; metres)\n")
        for ts, p, q, _ in truth:
            f.write("%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n" % (ts, *p, *q))
    with open(os.path.join(HERE, "ndi_session.json"), "w") as f:
        json.dump(expect, f, indent=1, sort_keys=True)
        f.write("\n")


def crc16b(b):
    c = 0
    for ch in b:
        c ^= ch
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
    return c


def bx_frame(k, frame, missing2, corrupt=False):
    """A BX option 0001 reply: header, body (float32 little-endian), CRCs."""
    q, p = pose(k)
    body = struct.pack("<B", 2)
    body += struct.pack("<BB8fII", 1, 1, *q, *p, 0.25, 0x31, frame)
    if missing2:
        body += struct.pack("<BBII", 2, 2, 0x71, frame)
    else:
        body += struct.pack("<BB8fII", 2, 1, 1, 0, 0, 0, 123.45, -5.0, -1500.0, 0.08, 0x31, frame)
    body += struct.pack("<H", 0)
    head = struct.pack("<BBH", 0xC4, 0xA5, len(body))
    head += struct.pack("<H", crc16b(head))
    crc = crc16b(body) ^ (0x0100 if corrupt else 0)
    return (head + body + struct.pack("<H", crc)).decode("latin-1")


def f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def main_bx():
    """ndi_bx.{txt,tum,json}: the same device polled with BX at 9600 baud."""
    s = Script()
    truth, expect = [], dict(datagrams=0, frames=0, poses_written=0, bad=0, duplicates_dropped=0,
                             body=1)
    s.add("!", "break")
    s.add("<", reply("RESET"), dt=0.3)
    s.exchange("INIT:", reply("OKAY"))
    s.exchange("PHSR:02", reply("020100102001"))
    s.exchange("PINIT:01", reply("OKAY"))
    s.exchange("PINIT:02", reply("OKAY"))
    s.exchange("PHSR:03", reply("020101102011"))
    s.exchange("PENA:01D", reply("OKAY"))
    s.exchange("PENA:02D", reply("OKAY"))
    s.exchange("TSTART:", reply("OKAY"))
    frame, k = 500, 0
    for i in range(24):
        dup = i > 0 and i % 8 == 0
        if not dup:
            frame += 1
            k += 1
        if i == 10:
            s.exchange("BX:0001", bx_frame(k, frame, i % 5 == 3, corrupt=True))
            expect["datagrams"] += 1
            expect["bad"] += 1
        s.exchange("BX:0001", bx_frame(k, frame, i % 5 == 3))
        s.t += 1.0 / HZ - 0.004
        expect["datagrams"] += 1
        if dup:
            expect["duplicates_dropped"] += 1
            continue
        expect["frames"] += 1
        q, p = pose(k)
        qf = [f32(v) for v in q]
        n = math.sqrt(sum(v * v for v in qf))
        truth.append((frame / HZ, [f32(v) / 1000 for v in p], [qf[1] / n, qf[2] / n, qf[3] / n, qf[0] / n]))
    expect["poses_written"] = len(truth)
    with open(os.path.join(HERE, "ndi_bx.txt"), "w") as f:
        f.write("# NDI Combined API conversation polled with BX:0001 (binary replies), constructed\n"
                "# by tests/data/ndi_make.py from the BX reply layout of the Combined API guide as\n"
                "# ndicapi implements it (C4 A5, length, header CRC, body of float32 transforms,\n"
                "# body CRC; little-endian). Not recorded from a device. 9600 baud (no COMM), 24\n"
                "# polls, duplicates every 8th, poll 10 answered once with a corrupted body CRC.\n")
        f.write("# frame_hz 60\n")
        f.write("\n".join(s.lines) + "\n")
    with open(os.path.join(HERE, "ndi_bx.tum"), "w") as f:
        f.write("# expected decode of ndi_bx.txt (handle 1), written by ndi_make.py\n")
        for ts, p, q in truth:
            f.write("%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n" % (ts, *p, *q))
    with open(os.path.join(HERE, "ndi_bx.json"), "w") as f:
        json.dump(expect, f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main()
    main_bx()
