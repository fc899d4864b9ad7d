#!/usr/bin/env bash
# End to end: the unmodified handeyed on a simulated 12 s session (camera
# replay backend, the tracker.pcap sent over real UDP by `handeye replay`),
# LCM on loopback multicast (ttl=0). Checks:
#  - malformed datagrams sent to the tracker port are counted, not fatal;
#  - `handeyectl calibrate --wait --window 10` publishes a result whose
#    transform, scale and time offset agree with truth.json (compare.py:
#    5 x the reported sigma plus the simulation's per-pose noise floor);
#  - a second "calibrate now" during the solve is refused (exit 1, reason);
#  - the result names the report of the calibration (STATE_DIR/report/index.html);
#  - status shows the calibration valid; SIGTERM stops cleanly (exit 0);
#  - a restart reloads and republishes the persisted calibration, also after
#    SIGKILL; a damaged state file is refused (tests/test_persist.c kills a
#    process at random instants inside the save itself);
#  - reset answers, invalidates and removes the state file.
set -u
. "$(dirname "$0")/lib.bash"
e2e_ports
e2e_route || exit 1
WORK=$ROOT/$B/e2e/work/calibrate.$$
rm -rf "$WORK"; mkdir -p "$WORK"
trap 'e2e_cleanup; [ "${E2E_KEEP:-0}" = 1 ] || rm -rf "$WORK"' EXIT

e2e_session good --seed 3 --duration 12 --fps 30 || exit 1
CAMERA_SOURCE="replay:$SESSION"
e2e_conf "$WORK/handeyed.conf" "$SESSION"

echo "session $SESSION, LCM $LCM_URL, tracker port $TRK_PORT"
e2e_start "$WORK/handeyed.conf" "$WORK/daemon.log"
e2e_replay "$SESSION/tracker.pcap"
e2e_wait_ready || { cat "$WORK/daemon.log"; exit 1; }
sleep 2

# malformed datagrams on the tracker port: 20 of them, all kinds of wrong
/usr/bin/python3 - "$TRK_PORT" <<'PY'
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
bad = [b"", b"\x00" * 300, b"fr 12\r\n6d 1 [0 1.0][1 2 3 4 5 6][1 2 3]\r\n",
       b"fr x\r\n", b"6d 99 [", b"fr 1\r\n6d 1 [0 nan][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1]\r\n",
       bytes(range(256))]
for i in range(20):
    s.sendto(bad[i % len(bad)], ("127.0.0.1", int(sys.argv[1])))
PY
sleep 7
e2e_ctl status > "$WORK/status0.json"
e2e_expect "status while capturing" [ "$(e2e_json "$WORK/status0.json" 'd["state"]')" = capturing ]
# guidance: the session's motion calibrates (below), so the window meets the
# criteria the hint is derived from
e2e_expect "motion hint: enough motion" \
	[ "$(e2e_json "$WORK/status0.json" 'd["motion"]["hint"]')" = "enough motion: calibrate now" ]
e2e_expect "motion ready, progress 1" \
	[ "$(e2e_json "$WORK/status0.json" 'd["motion"]["ready"] and d["motion"]["progress"] == 1')" = True ]

e2e_ctl --timeout $E2E_CAL_TIMEOUT calibrate --wait --window 10 > "$WORK/result.json" &
first=$!
sleep 1.5
# a second "calibrate now" while the first one solves
e2e_ctl calibrate > "$WORK/second.json"; echo $? > "$WORK/second.rc"
wait "$first"; wait_rc=$?
e2e_expect "calibrate --wait exit 0" [ "$wait_rc" -eq 0 ]
cat "$WORK/result.json"
/usr/bin/python3 "$ROOT/tests/e2e/compare.py" "$WORK/result.json" "$SESSION/truth.json"
e2e_expect "result agrees with truth.json" [ $? -eq 0 ]
e2e_expect "result is current" [ "$(e2e_json "$WORK/result.json" 'd["current"]')" = True ]
e2e_expect "the result names its report, in the state directory" \
  [ "$(e2e_json "$WORK/result.json" 'd["report"]')" = "$WORK/state/report/index.html" ]
e2e_expect "and the report is there, with its figures" \
  bash -c "[ \$(grep -c '<svg' '$WORK/state/report/index.html') -ge 4 ]"
# the window spans the 10 s asked for (at least the 90 % the daemon requires recorded),
# stamped in the camera's clock (the session's rgb.txt times start at 11499 s)
e2e_expect "window hardware timestamps in the camera clock" \
	[ "$(e2e_json "$WORK/result.json" '9.0 <= d["window"]["camera_ts"][1] - d["window"]["camera_ts"][0] <= 10.0 and d["window"]["camera_ts"][0] > 11499')" = True ]

grep -q "refused: a calibration is already running" "$WORK/daemon.log"
e2e_expect "second calibrate during the solve refused" [ $? -eq 0 ]
e2e_expect "second calibrate exit 1 with the reason" [ "$(cat "$WORK/second.rc")" = 1 ]

e2e_ctl status > "$WORK/status1.json"
e2e_expect "calibration valid" [ "$(e2e_json "$WORK/status1.json" 'd["calibration"]["valid"]')" = True ]
e2e_expect "20 malformed datagrams counted" \
	[ "$(e2e_json "$WORK/status1.json" 'd["bad"]["tracker"] >= 20')" = True ]
e2e_expect "no capture drops" [ "$(e2e_json "$WORK/status1.json" 'd["drops"]["camera"]')" = 0 ]

kill -TERM "$DAEMON_PID"; wait "$DAEMON_PID"; rc=$?
e2e_expect "SIGTERM: clean exit 0" [ "$rc" -eq 0 ]
e2e_expect "state file written" [ -s "$WORK/state/calibration.state" ]

# restart: the persisted calibration is reloaded and republished
e2e_start "$WORK/handeyed.conf" "$WORK/daemon2.log"
e2e_wait_ready || { cat "$WORK/daemon2.log"; exit 1; }
e2e_ctl status > "$WORK/status2.json"
e2e_expect "reloaded at start" [ "$(e2e_json "$WORK/status2.json" 'd["calibration"]["valid"]')" = True ]
grep -q "reloaded from" "$WORK/daemon2.log"
e2e_expect "reload logged" [ $? -eq 0 ]

# SIGKILL (no clean stop, at whatever point the loop is): the state file is intact
cp "$WORK/state/calibration.state" "$WORK/saved.state"
kill -KILL "$DAEMON_PID"; wait "$DAEMON_PID" 2>/dev/null
e2e_start "$WORK/handeyed.conf" "$WORK/daemon3.log"
e2e_wait_ready || { cat "$WORK/daemon3.log"; exit 1; }
e2e_ctl status > "$WORK/status3.json"
e2e_expect "after SIGKILL the calibration reloads" \
	[ "$(e2e_json "$WORK/status3.json" 'd["calibration"]["valid"]')" = True ]
kill -KILL "$DAEMON_PID"; wait "$DAEMON_PID" 2>/dev/null
# a damaged file (half of it) is refused with a message, never half-used
head -c 700 "$WORK/saved.state" > "$WORK/state/calibration.state"
e2e_start "$WORK/handeyed.conf" "$WORK/daemon4.log"
e2e_wait_ready || { cat "$WORK/daemon4.log"; exit 1; }
e2e_ctl status > "$WORK/status4.json"
e2e_expect "damaged state file: no calibration" \
	[ "$(e2e_json "$WORK/status4.json" 'd["calibration"]["valid"]')" = False ]
grep -q "checksum line missing or wrong (file damaged); starting without a calibration" "$WORK/daemon4.log"
e2e_expect "damaged state file reported" [ $? -eq 0 ]
cp "$WORK/saved.state" "$WORK/state/calibration.state"
e2e_ctl reset > "$WORK/reset.json"
e2e_expect "reset answered" [ "$(e2e_json "$WORK/reset.json" 'd["command_outcome"]')" = done ]
e2e_expect "reset invalidates" [ "$(e2e_json "$WORK/reset.json" 'd["calibration"]["valid"]')" = False ]
e2e_expect "reset removes the state file" [ ! -e "$WORK/state/calibration.state" ]
[ "$E2E_FAILED" -eq 0 ] || { echo "--- daemon log"; cat "$WORK/daemon.log"; }
exit $((E2E_FAILED > 0))
