#!/usr/bin/env bash
# End to end with an MJPEG camera and deferred decoding (the daemon's default
# [camera] decode): the simulated 12 s session of daemon_calibrate.sh, its
# frames encoded as JPEG (OpenCV, quality 85) into a V4L2 recording played by
# the fake V4L2 device through the real V4L2 driver; the tracker.pcap over UDP.
# The recording's buffers carry the session's rgb.txt times ("timestamp copy",
# as a device whose stamps are not CLOCK_MONOTONIC): the camera clock is then
# the session's, so truth.json's time offset applies as in daemon_calibrate.sh
# (the driver maps the device's stamps onto the host clock by the lower
# envelope of their read times, as the tracker's).
# Two frames are damaged on purpose: one without the SOI marker (the driver
# counts it bad), and two consecutive ones cut to 300 bytes inside their headers
# (SOI intact: of two neighbours keep_fps 15 of 30 keeps one, as JPEG in the
# ring; the worker counts it, skips it and logs it). Checks:
#  - `calibrate --wait --window 10` agrees with truth.json (compare.py), the
#    window's JPEG that did not decode is logged and the rest calibrate;
#  - the frame ring held JPEGs (the log's camera counters on SIGTERM: frames
#    read, none decoded at capture), no capture drops; clean exit.
set -u
. "$(dirname "$0")/lib.bash"
e2e_ports
e2e_route || exit 1
WORK=$ROOT/$B/e2e/work/mjpeg.$$
rm -rf "$WORK"; mkdir -p "$WORK"
trap 'e2e_cleanup; [ "${E2E_KEEP:-0}" = 1 ] || rm -rf "$WORK"' EXIT

e2e_session good --seed 3 --duration 12 --fps 30 || exit 1
REC=$WORK/camera_mjpg.rec
# the damaged frames: inside the 10 s window asked for at t = 11 s
/usr/bin/python3 - "$SESSION" "$REC" 200 230 231 <<'PY' || { echo "e2e: cannot write $REC"; exit 1; }
import sys, cv2
session, rec, no_soi = sys.argv[1], sys.argv[2], int(sys.argv[3])
cut = [int(a) for a in sys.argv[4:]]
rows = [l.split() for l in open(session + "/rgb.txt") if l.strip() and not l.startswith("#")]
first = cv2.imread(session + "/" + rows[0][1], cv2.IMREAD_GRAYSCALE)
h, w = first.shape
with open(rec, "wb") as f:
    f.write(b"V4L2REC 1\n# the e2e session's frames as JPEG (tests/e2e/daemon_mjpeg.sh)\n")
    f.write(b"driver uvcvideo\ncard e2e MJPEG camera\nbus_info usb-e2e\n")
    f.write(b"format MJPG %d %d\ninterval 1 30\ntimestamp copy\nend_header\n" % (w, h))
    for i, (ts, name) in enumerate(rows):
        img = cv2.imread(session + "/" + name, cv2.IMREAD_GRAYSCALE)
        ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        data = jpg.tobytes()
        if i == no_soi:
            data = b"\x00" + data[1:]
        if i in cut:
            data = data[:300]
        us = int(round(float(ts) * 1e6))
        f.write(b"frame %d %d %d %d\n" % (i, us, len(data), len(data)) + data + b"\n")
PY
CAMERA_SOURCE="v4l2-fake:$REC"
# a second [camera] block at the end (the INI allows it; keys may not repeat)
e2e_conf "$WORK/handeyed.conf" "$SESSION" "[camera]" "format = MJPG" "decode = deferred"

echo "session $SESSION (as MJPEG), LCM $LCM_URL, tracker port $TRK_PORT"
e2e_start "$WORK/handeyed.conf" "$WORK/daemon.log"
e2e_replay "$SESSION/tracker.pcap"
e2e_wait_ready || { cat "$WORK/daemon.log"; exit 1; }
sleep 9
# under AddressSanitizer (make asan) the solve runs several times slower (lib.bash)
e2e_ctl --timeout $E2E_CAL_TIMEOUT calibrate --wait --window 10 > "$WORK/result.json"
e2e_expect "calibrate --wait exit 0" [ $? -eq 0 ]
cat "$WORK/result.json"
/usr/bin/python3 "$ROOT/tests/e2e/compare.py" "$WORK/result.json" "$SESSION/truth.json"
e2e_expect "result from deferred-decoded JPEGs agrees with truth.json" [ $? -eq 0 ]
# frames 230 and 231 are cut: at keep_fps one of them is kept, with fast motion
# (fast_keep_fps) both: 1 or 2 in the window
n_cut=$(sed -n "s/.*: \([12]\) of the window's JPEG frames did not decode and were skipped (first: camera frame 23[01]:.*/\1/p" "$WORK/daemon.log")
e2e_expect "the cut JPEG counted, skipped and logged by the worker" [ -n "$n_cut" ]
# frames of the window the pipelined tracker skipped as still are not decoded
n_still=$(sed -n "s/.*pipelined: .* \([0-9]*\) skipped while the scope was still.*/\1/p" "$WORK/daemon.log")
n_dec=$(e2e_json "$WORK/result.json" "d['window']['frames_used'] - ${n_cut:-1} - ${n_still:-0}")
grep -Eq "calibration \(command [0-9]+\): $n_dec JPEG frames decoded by the worker in [0-9]+ ms" "$WORK/daemon.log"
e2e_expect "the window's other JPEGs decoded by the worker (and timed)" [ $? -eq 0 ]
grep "decoded by the worker in" "$WORK/daemon.log"
e2e_ctl status > "$WORK/status.json"
e2e_expect "no capture drops" [ "$(e2e_json "$WORK/status.json" 'd["drops"]["camera"]')" = 0 ]
kill -TERM "$DAEMON_PID"; wait "$DAEMON_PID"; rc=$?
e2e_expect "SIGTERM: clean exit 0" [ "$rc" -eq 0 ]
grep -Eq "camera closed: [0-9]+ frames read, .* 1 bad, 0 JPEGs over the ring slot" "$WORK/daemon.log"
e2e_expect "the frame without SOI counted bad by the driver, no JPEG decoded at capture" [ $? -eq 0 ]
[ "$E2E_FAILED" -eq 0 ] || { echo "--- daemon log"; cat "$WORK/daemon.log"; }
exit $((E2E_FAILED > 0))
