#!/usr/bin/env bash
# demo.bash: what `make demo` runs (see daemon/demo.mk).
set -u
. "$(dirname "$0")/lib.bash"
e2e_ports
e2e_route || exit 1
WORK=$ROOT/$B/demo/run
rm -rf "$WORK"; mkdir -p "$WORK"
trap 'e2e_cleanup' EXIT

echo "== simulating a 12 s endoscope session (640x480, 30 fps, DTrack 60 Hz) ..."
e2e_session good --seed 3 --duration 12 --fps 30 || exit 1
CAMERA_SOURCE="replay:$SESSION"
e2e_conf "$WORK/handeyed.conf" "$SESSION"
echo "== starting handeyed (config $WORK/handeyed.conf, log $WORK/daemon.log)"
e2e_start "$WORK/handeyed.conf" "$WORK/daemon.log"
e2e_replay "$SESSION/tracker.pcap"
e2e_wait_ready || { cat "$WORK/daemon.log"; exit 1; }
echo "== moving the scope for 11 s (the session plays in real time) ..."
sleep 10
e2e_ctl status
echo "== calibrate now (handeyectl calibrate --wait --window 10)"
e2e_ctl calibrate --wait --window 10 > "$WORK/result.json"; rc=$?
/usr/bin/python3 - "$WORK/result.json" "$SESSION/truth.json" <<'PY'
import json, math, sys
r = json.load(open(sys.argv[1])); t = json.load(open(sys.argv[2]))
print("status: %s %s" % (r["status"], r.get("reason", "")))
if r["status"] == "ok":
    print("%-28s %-34s %-34s" % ("", "published (HANDEYE_RESULT)", "truth.json"))
    f = lambda v: "[" + ", ".join("%.4f" % x for x in v) + "]"
    print("%-28s %-34s %-34s" % ("q_marker_camera [w x y z]", f(r["q_marker_camera"]), f(t["q_marker_camera"])))
    print("%-28s %-34s %-34s" % ("t_marker_camera (m)", f(r["t_marker_camera_m"]), f(t["t_marker_camera_m"])))
    print("%-28s %-34s %-34s" % ("time_offset_s", "%.4f" % r["time_offset_s"], "%.4f" % t["time_offset_s"]))
    print("%-28s %-34s %-34s" % ("scale_m_per_eye_unit", "%.6f" % r["scale_m_per_eye_unit"], "(raw session: SfM's own unit)"))
    dot = abs(sum(a * b for a, b in zip(r["q_marker_camera"], t["q_marker_camera"])))
    print("error: rotation %.3f deg (sigma %.3f), translation %.2f mm (sigma %.2f), offset %.2f ms; solve %.1f s" % (
        math.degrees(2 * math.acos(min(1, dot))), r["sigma"]["rot_deg"],
        1000 * math.dist(r["t_marker_camera_m"], t["t_marker_camera_m"]), r["sigma"]["trans_mm"],
        1000 * abs(r["time_offset_s"] - t["time_offset_s"]), r["elapsed_ms"] / 1000))
PY
echo "== full result: $WORK/result.json, daemon log: $WORK/daemon.log"
exit $rc
