#!/usr/bin/env bash
# End to end, fault runs of the unmodified handeyed (see daemon_calibrate.sh
# for the set-up):
#  - the tracker stream stops mid-window (a recording cut at 45 %):
#    "calibrate now" is refused with a reason naming the tracker, status
#    leaves "capturing";
#  - degenerate motion (a --still session): rejected or failed with a reason,
#    no calibration becomes valid;
#  - the camera is unplugged (the V4L2 driver over the fake device replaying
#    the session's frames with an "unplug" record): the daemon survives,
#    the driver reopens and frames keep coming.
set -u
. "$(dirname "$0")/lib.bash"
e2e_ports
e2e_route || exit 1
WORK=$ROOT/$B/e2e/work/faults.$$
rm -rf "$WORK"; mkdir -p "$WORK"
trap 'e2e_cleanup; [ "${E2E_KEEP:-0}" = 1 ] || rm -rf "$WORK"' EXIT

e2e_session good --seed 3 --duration 12 --fps 30 || exit 1
GOOD=$SESSION
e2e_session still --seed 4 --duration 6 --fps 30 --width 320 --height 240 --still || exit 1
STILL=$SESSION

echo "-- tracker stops mid-window"
/usr/bin/python3 - "$GOOD/tracker.pcap" "$WORK/cut.pcap" 0.45 <<'PY'
import struct, sys
data = open(sys.argv[1], "rb").read()
recs, off = [], 24
while off + 16 <= len(data):
    n = struct.unpack_from("<I", data, off + 8)[0]
    recs.append(data[off:off + 16 + n]); off += 16 + n
keep = recs[:int(len(recs) * float(sys.argv[3]))]
open(sys.argv[2], "wb").write(data[:24] + b"".join(keep))
PY
CAMERA_SOURCE="replay:$GOOD"
e2e_conf "$WORK/cut.conf" "$GOOD"
e2e_start "$WORK/cut.conf" "$WORK/cut.log"
e2e_replay "$WORK/cut.pcap"
e2e_wait_ready || { cat "$WORK/cut.log"; exit 1; }
sleep 10
e2e_ctl status > "$WORK/cut_status.json"
e2e_expect "tracker stalled: not capturing" \
	[ "$(e2e_json "$WORK/cut_status.json" 'd["state"]')" = waiting ]
e2e_ctl --timeout $E2E_CAL_TIMEOUT calibrate --wait --window 10 > "$WORK/cut.json"; rc=$?
e2e_expect "calibrate refused (exit 1)" [ "$rc" -eq 1 ]
e2e_expect "reason names the tracker" \
	[ "$(e2e_json "$WORK/cut.json" '"tracker" in d["reason"]')" = True ]
cat "$WORK/cut.json" | cut -c1-200
kill -TERM "$DAEMON_PID"; wait "$DAEMON_PID"
e2e_expect "clean stop" [ $? -eq 0 ]

echo "-- degenerate motion"
rm -rf "$WORK/state"
CAMERA_SOURCE="replay:$STILL"
e2e_conf "$WORK/still.conf" "$STILL"
e2e_start "$WORK/still.conf" "$WORK/still.log"
e2e_replay "$STILL/tracker.pcap"
e2e_wait_ready || { cat "$WORK/still.log"; exit 1; }
sleep 5
e2e_ctl --timeout $E2E_CAL_TIMEOUT calibrate --wait --window 4 > "$WORK/still.json"; rc=$?
e2e_expect "still motion: exit 1" [ "$rc" -eq 1 ]
e2e_expect "still motion: rejected or failed with a reason" \
	[ "$(e2e_json "$WORK/still.json" 'd["status"] in ("rejected", "failed") and len(d["reason"]) > 10')" = True ]
echo "  reason: $(e2e_json "$WORK/still.json" 'd["reason"]')"
e2e_ctl status > "$WORK/still_status.json"
e2e_expect "still motion: no valid calibration" \
	[ "$(e2e_json "$WORK/still_status.json" 'd["calibration"]["valid"]')" = False ]
kill -TERM "$DAEMON_PID"; wait "$DAEMON_PID"

echo "-- camera unplug (V4L2 driver over the fake device)"
/usr/bin/python3 - "$STILL" "$WORK/unplug.rec" <<'PY'
import cv2, sys
sess, out = sys.argv[1], sys.argv[2]
lines = [l.split() for l in open(sess + "/rgb.txt") if l.strip() and not l.startswith("#")]
w = h = None
with open(out, "wb") as f:
    body = []
    for i, (t, path) in enumerate(lines):
        img = cv2.imread(sess + "/" + path, cv2.IMREAD_GRAYSCALE)
        h, w = img.shape
        ts_us = int(round((float(t) - float(lines[0][0])) * 1e6)) + 1000000
        body.append(b"frame %d %d %d %d\n" % (i, ts_us, w * h, w * h) + img.tobytes() + b"\n")
        if i == len(lines) // 2:
            body.append(b"unplug %d 500\n" % (ts_us + 10000))
    f.write(b"V4L2REC 1\n# e2e daemon_faults.sh: frames of a simulated session, unplugged halfway\n")
    f.write(b"driver uvcvideo\ncard simulated endoscope\nbus_info usb-e2e\n")
    f.write(b"format GREY %d %d\ninterval 1 30\ntimestamp monotonic eof\nend_header\n" % (w, h))
    f.write(b"".join(body))
PY
CAMERA_SOURCE="v4l2-fake:$WORK/unplug.rec"
e2e_conf "$WORK/unplug.conf" "$STILL"
e2e_start "$WORK/unplug.conf" "$WORK/unplug.log"
e2e_replay "$STILL/tracker.pcap"
e2e_wait_ready || { cat "$WORK/unplug.log"; exit 1; }
sleep 6
e2e_ctl status > "$WORK/unplug_status.json"
e2e_expect "daemon alive after the unplug" kill -0 "$DAEMON_PID"
n=$(e2e_json "$WORK/unplug_status.json" 'd["samples"]["camera"]')
echo "  frames kept (keep_fps 15 of 30) across the unplug: $n of 90"
# the unplug is after frame 90 (45 kept): more than 45 + 10 kept means the
# driver re-opened and frames resumed
e2e_expect "frames resumed after the re-open" [ "$n" -gt 55 ]
e2e_ctl --timeout $E2E_CAL_TIMEOUT calibrate --wait --window 4 > "$WORK/unplug.json"; rc=$?
e2e_expect "calibrate after the unplug is answered" [ "$rc" -le 1 ]
kill -TERM "$DAEMON_PID"; wait "$DAEMON_PID"
e2e_expect "clean stop after the unplug" [ $? -eq 0 ]
[ "$E2E_FAILED" -eq 0 ] || { for l in "$WORK"/*.log; do echo "--- $l"; cat "$l"; done; }
exit $((E2E_FAILED > 0))
