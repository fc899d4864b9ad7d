#!/usr/bin/python3
"""lcm_raw.py: raw LCM over UDP multicast for the hostile-input end-to-end test.

Speaks LCM's small-message wire format (magic "LC02", sequence number, channel,
NUL, payload) directly, so that it can send what lcm-gen's encoders never
would, and decodes handeyed's answers with the layouts generated from proto/
(build/gen/lcm/handeye_wire.h: one letter per scalar, see proto/wire_spec.pl).

  lcm_raw.py B PORT forge            forged command_t, result_t, status_t
  lcm_raw.py B PORT burst ROUNDS N   ROUNDS x (N junk messages, one STATUS);
                                     prints JSON: answers per seq, commands_bad
  lcm_raw.py B PORT dup              a (sender, seq) repeated after 40 others
  lcm_raw.py B PORT inject           a sender that would forge a log line
  lcm_raw.py B PORT flood-status S   forged status_t/result_t for S seconds
"""
import json
import os
import random
import re
import socket
import struct
import sys
import time

GROUP = "239.255.76.67"
MAGIC = 0x4C433032
SIZES = {"L": 8, "I": 4, "H": 2, "B": 1, "D": 8, "F": 4}
FMT = {"L": ">q", "I": ">i", "H": ">h", "B": ">b", "D": ">d", "F": ">f"}


def layouts(b):
    text = open(os.path.join(b, "gen/lcm/handeye_wire.h")).read()
    return dict(re.findall(r'#define HANDEYE_WIRE_(\w+) "(\w+)"', text))


def fingerprint(b, typ):
    """The LCM fingerprint of a struct of primitives: the base hash rotated by 1."""
    text = open(os.path.join(b, "gen/lcm/handeye_%s.c" % typ)).read()
    base = int(re.search(r"\(uint64_t\)0x([0-9a-f]+)LL", text).group(1), 16)
    fp = ((base << 1) & 0xFFFFFFFFFFFFFFFF) + ((base >> 63) & 1)
    return struct.pack(">Q", fp)


def decode(layout, payload):
    """Values of a message in field order (strings as bytes), or None."""
    pos, out = 8, []
    for c in layout:
        if c == "S":
            (n,) = struct.unpack_from(">i", payload, pos)
            out.append(payload[pos + 4:pos + 4 + n - 1])
            pos += 4 + n
        else:
            out.append(struct.unpack_from(FMT[c], payload, pos)[0])
            pos += SIZES[c]
    return out if pos == len(payload) else None


def udp_rcvbuf_errors():
    """The kernel's count of UDP datagrams dropped for a full socket buffer."""
    rows = [l.split() for l in open("/proc/net/snmp") if l.startswith("Udp:")]
    return int(rows[1][rows[0].index("RcvbufErrors")])


def lstring(s, length=None):
    return struct.pack(">i", len(s) + 1 if length is None else length) + s


def command(fp, seq, sender, action=2, window=0.0, sender_len=None, nul=True):
    body = sender + (b"\0" if nul else b"")
    return (fp + struct.pack(">qq", 123, seq) + lstring(sender, sender_len)[:4] + body +
            struct.pack(">bd", action, window))


class Lcm:
    def __init__(self, port):
        self.port = port
        self.seq = 0
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        self.tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.rx.bind(("", port))
        mreq = socket.inet_aton(GROUP) + socket.inet_aton("127.0.0.1")
        self.rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        self.rx.setblocking(False)

    def send(self, channel, payload):
        self.seq += 1
        pkt = struct.pack(">II", MAGIC, self.seq) + channel.encode() + b"\0" + payload
        self.tx.sendto(pkt, (GROUP, self.port))

    def recv(self, timeout):
        """(channel, payload) messages received within timeout seconds (times
        E2E_WAIT_SCALE: a sanitizer build answers later; listening longer lets
        no wrong answer through)."""
        timeout *= float(os.environ.get("E2E_WAIT_SCALE", "1"))
        out, end = [], time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                pkt = self.rx.recv(70000)
            except BlockingIOError:
                time.sleep(0.002)
                continue
            if len(pkt) < 8 or struct.unpack_from(">I", pkt)[0] != MAGIC:
                continue
            ch, _, payload = pkt[8:].partition(b"\0")
            out.append((ch.decode(errors="replace"), payload))
        return out


def status_fields(b, payload):
    lay = layouts(b)["status_t"]
    v = decode(lay, payload)
    if v is None:
        return None
    # field order of proto/status_t.lcm: utime, command_seq, command_sender,
    # command_outcome, state, solving_seq, last_accepted_seq, last_accepted_sender,
    # rate_hz[2], samples[2], drops[2], bad[2], fill_s[2], last_mono_ns[2],
    # last_hw_ts[2], commands_bad, ...
    return {"command_seq": v[1], "sender": v[2], "outcome": v[3], "commands_bad": v[22]}


def answers(b, msgs):
    """Status and result answers: list of (command_seq, sender, kind/outcome)."""
    lay_r = layouts(b)["result_t"]
    out, bad = [], []
    for ch, p in msgs:
        if ch == "HANDEYE_STATUS":
            s = status_fields(b, p)
            if s:
                bad.append(s["commands_bad"])
                if s["command_seq"]:
                    out.append((s["command_seq"], s["sender"], s["outcome"]))
        elif ch == "HANDEYE_RESULT":
            v = decode(lay_r, p)
            if v and v[1]:
                out.append((v[1], v[2], v[3]))
    return out, bad


def main():
    b, port, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    fp_cmd = fingerprint(b, "command_t")
    fp_status = fingerprint(b, "status_t")
    fp_result = fingerprint(b, "result_t")
    lcm = Lcm(port)
    if mode == "forge":
        for n in (-1, -2 ** 31, 2 ** 31 - 1, 0, 1 << 20):
            lcm.send("HANDEYE_COMMAND", command(fp_cmd, 7, b"A", sender_len=n))
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, 8, b"A", nul=False))
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, 9, b"A") + b"\0\0")
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, 10, b"A")[:-3])
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, 11, b"x" * 200))
        for fp in (fp_status, fp_result):
            lcm.send("HANDEYE_COMMAND", fp + struct.pack(">qq", 1, 2) + struct.pack(">i", -1))
        print(json.dumps({"sent": 14}))
    elif mode == "flood-status":
        end = time.monotonic() + float(sys.argv[4])
        k = 0
        while time.monotonic() < end:
            for fp, ch in ((fp_status, "HANDEYE_STATUS"), (fp_result, "HANDEYE_RESULT")):
                n = (-1, -2 ** 31, 2 ** 30)[k % 3]
                lcm.send(ch, fp + struct.pack(">qq", 1, 1) + struct.pack(">i", n) + b"A")
                k += 1
            time.sleep(0.002)
        print(json.dumps({"sent": k}))
    elif mode == "burst":
        rounds, junk_n = int(sys.argv[4]), int(sys.argv[5])
        rng = random.Random(11)
        base = int(time.time() * 1e6)
        drops0 = udp_rcvbuf_errors()
        msgs = lcm.recv(1.0)
        for r in range(rounds):
            for i in range(junk_n):
                kind = i % 3
                if kind == 0:
                    junk = bytes(rng.getrandbits(8) for _ in range(46))
                elif kind == 1:
                    junk = command(fp_cmd, base + r, b"junk", sender_len=-1)
                else:
                    junk = fp_cmd + bytes(rng.getrandbits(8) for _ in range(30))
                lcm.send("HANDEYE_COMMAND", junk)
                if i % 10 == 9:  # paced: a 212 kB socket buffer holds ~150 small datagrams
                    msgs += lcm.recv(0.001)
            lcm.send("HANDEYE_COMMAND", command(fp_cmd, base + r, b"burst", action=2))
            msgs += lcm.recv(0.3)
        msgs += lcm.recv(1.5)
        # the count after all of it, in the answer to one more STATUS
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, base + rounds, b"final", action=2))
        msgs += lcm.recv(1.0)
        got, bad = answers(b, msgs)
        final = [s for ch, p in msgs if ch == "HANDEYE_STATUS"
                 for s in [status_fields(b, p)] if s and s["sender"] == b"final"]
        per = {}
        for seq, sender, _ in got:
            if sender == b"burst":
                per[seq - base] = per.get(seq - base, 0) + 1
        print(json.dumps({"answers": per, "commands_bad_first": bad[0] if bad else None,
                          "commands_bad_last": final[0]["commands_bad"] if final else None,
                          "kernel_drops": udp_rcvbuf_errors() - drops0, "sent": rounds * junk_n}))
    elif mode == "dup":
        base = int(time.time() * 1e6)
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, base, b"dup"))
        msgs = lcm.recv(0.5)
        for i in range(40):
            lcm.send("HANDEYE_COMMAND", command(fp_cmd, base + 1 + i, b"other"))
            msgs += lcm.recv(0.06)
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, base, b"dup"))
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, base - 1, b"dup"))
        msgs += lcm.recv(0.6)
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, base + 100, b"dup"))
        msgs += lcm.recv(0.8)
        got, _ = answers(b, msgs)
        dup = [seq - base for seq, sender, _ in got if sender == b"dup"]
        print(json.dumps({"dup_answers": dup}))
    elif mode == "inject":
        sender = b"x\nhandeyed: calibration (command 42): ok \x1b[31m"
        lcm.send("HANDEYE_COMMAND", command(fp_cmd, 42, sender, action=1))
        msgs = lcm.recv(1.0)
        got, _ = answers(b, msgs)
        print(json.dumps({"answers": [[s, o.decode(errors="replace")]
                                      for s, _, o in got if s == 42]}))
    else:
        sys.exit("lcm_raw.py: unknown mode %s" % mode)


if __name__ == "__main__":
    main()
