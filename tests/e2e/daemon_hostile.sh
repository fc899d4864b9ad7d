#!/usr/bin/env bash
# End to end, hostile input to the unmodified handeyed and handeyectl (set-up
# as in daemon_calibrate.sh; raw LCM packets from tests/e2e/lcm_raw.py):
#  - forged command_t (sender length -1, -2^31, 2^31-1, 0, 1 MiB; no NUL;
#    trailing bytes; truncated; a 200-byte sender; other types' fingerprints):
#    the daemon lives and still answers;
#  - handeyectl status while forged status_t/result_t flood its channels;
#  - 20 x (1000 junk messages, then a STATUS): every STATUS answered once,
#    every junk message counted in commands_bad;
#  - a (sender, seq) repeated after 40 other commands, and an older seq: not
#    answered again;
#  - a sender that would forge a log line is logged escaped;
#  - a second handeyed on the same state directory exits 1 naming the pid;
#  - a solve longer than solve_hang_s stops WATCHDOG=1 until it is done.
set -u
. "$(dirname "$0")/lib.bash"
e2e_ports
e2e_route || exit 1
WORK=$ROOT/$B/e2e/work/hostile.$$
rm -rf "$WORK"; mkdir -p "$WORK"
trap 'e2e_cleanup; [ "${E2E_KEEP:-0}" = 1 ] || rm -rf "$WORK"' EXIT
RAW="/usr/bin/python3 $ROOT/tests/e2e/lcm_raw.py $ROOT/$B $LCM_PORT"

e2e_session good --seed 3 --duration 12 --fps 30 || exit 1
CAMERA_SOURCE="replay:$SESSION"
# pipeline = 0: this test is the command path's; under AddressSanitizer the
# pipelined tracker keeps a core busy for the whole session, and the answers
# it times (0.8 s) came late (daemon_calibrate and daemon_mjpeg run it)
e2e_conf "$WORK/handeyed.conf" "$SESSION" "solve_hang_s = 1" "[calibration]" "pipeline = 0"
# under AddressSanitizer (make asan) the solve runs several times slower: the
# waits for it are longer there
# (E2E_CAL_TIMEOUT, lib.bash)
CAL_TIMEOUT=$E2E_CAL_TIMEOUT
if [ $E2E_ASAN = 1 ]; then
	export E2E_WAIT_SCALE=4 # lcm_raw.py listens 4 times as long for answers
fi

# the watchdog's notifications, stamped, into notify.log
/usr/bin/python3 - "$WORK/notify" "$WORK/notify.log" "$CAL_TIMEOUT" <<'PY' &
import socket, sys, time
s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
s.bind(sys.argv[1])
s.settimeout(float(sys.argv[3]))
with open(sys.argv[2], "w", buffering=1) as f:
    while True:
        try:
            m = s.recv(4096).decode(errors="replace")
        except socket.timeout:
            break
        f.write("%.3f %s\n" % (time.monotonic(), m.replace("\n", " | ")))
PY
E2E_PIDS+=("$!")
sleep 0.3
NOTIFY_SOCKET=$WORK/notify WATCHDOG_USEC=10000000 e2e_start "$WORK/handeyed.conf" "$WORK/daemon.log"
e2e_replay "$SESSION/tracker.pcap"
e2e_wait_ready || { cat "$WORK/daemon.log"; exit 1; }
sleep 9 # 9 s of the 12 s session recorded: a window of 8 s, while the streams still flow

echo "-- a solve past solve_hang_s (1 s)"
t0=$(/usr/bin/python3 -c 'import time; print(time.monotonic())')
e2e_ctl --timeout $CAL_TIMEOUT calibrate --wait --window 8 > "$WORK/result.json"
cat "$WORK/result.json"
t1=$(/usr/bin/python3 -c 'import time; print(time.monotonic())')
sleep 2
/usr/bin/python3 - "$WORK/notify.log" "$t0" "$t1" > "$WORK/gap.json" <<'PY'
import json, sys
t0, t1 = float(sys.argv[2]), float(sys.argv[3])
w = [float(l.split()[0]) for l in open(sys.argv[1]) if "WATCHDOG=1" in l]
inside = [t for t in w if t0 < t < t1]
gaps = [b - a for a, b in zip(w, w[1:]) if a < t1 and b > t0]
print(json.dumps({"solve_s": t1 - t0, "max_gap": max(gaps) if gaps else 0,
                  "after": len([t for t in w if t > t1])}))
PY
cat "$WORK/gap.json"
e2e_expect "the calibration ran (not refused)" \
  [ "$(e2e_json "$WORK/result.json" 'd["kind"]')" = calibration ]
e2e_expect "WATCHDOG=1 stops while the solve runs past 1 s" \
  [ "$(e2e_json "$WORK/gap.json" 'd["max_gap"] > min(2.0, d["solve_s"] - 1.5)')" = True ]
e2e_expect "and resumes after it" [ "$(e2e_json "$WORK/gap.json" 'd["after"] > 0')" = True ]
e2e_expect "the hang is logged" grep -q "taken as hung" "$WORK/daemon.log"
e2e_expect "the daemon kept its pid" kill -0 "$DAEMON_PID"


echo "-- forged commands"
$RAW forge > /dev/null
sleep 0.5
e2e_expect "daemon alive after forged commands" kill -0 "$DAEMON_PID"
e2e_ctl --timeout 2 status > "$WORK/s1.json"
e2e_expect "and answers a status" [ $? -eq 0 ]

echo "-- handeyectl under forged status_t / result_t"
$RAW flood-status 3 > /dev/null &
flood=$!
sleep 0.3
e2e_ctl --timeout 2 status > "$WORK/s2.json"; rc=$?
wait "$flood"
e2e_expect "handeyectl status exit 0 amid forged answers" [ "$rc" -eq 0 ]
e2e_expect "its JSON is the daemon's" [ "$(e2e_json "$WORK/s2.json" 'd["state"]')" != "" ]

echo "-- bursts of junk"
$RAW burst 20 1000 > "$WORK/burst.json"
cat "$WORK/burst.json"
e2e_expect "every STATUS after 1000 junk answered exactly once (20 of 20)" \
  [ "$(e2e_json "$WORK/burst.json" 'sorted(int(k) for k in d["answers"]) == list(range(20)) and set(d["answers"].values()) == {1}')" = True ]
# the sender is paced under the socket buffer, so the kernel drops none here; a slow
# (sanitizer) build may see the kernel drop a few, which are not the daemon's to count
e2e_expect "the kernel dropped at most 1 % of them (the sender is paced)" \
  [ "$(e2e_json "$WORK/burst.json" 'd["kernel_drops"] <= d["sent"] // 100')" = True ]
e2e_expect "every junk message that reached the daemon counted in commands_bad" \
  [ "$(e2e_json "$WORK/burst.json" 'd["commands_bad_last"] - d["commands_bad_first"] >= d["sent"] - d["kernel_drops"]')" = True ]

echo "-- repeated commands"
$RAW dup > "$WORK/dup.json"
cat "$WORK/dup.json"
e2e_expect "a repeated (sender, seq) and an older seq are not answered again" \
  [ "$(e2e_json "$WORK/dup.json" 'd["dup_answers"]')" = "[0, 100]" ]

echo "-- log injection"
$RAW inject > "$WORK/inject.json"
cat "$WORK/inject.json"
e2e_expect "the command is answered (refused: sender not printable)" \
  [ "$(e2e_json "$WORK/inject.json" 'len(d["answers"])')" = 1 ]
e2e_expect "no forged line in the log" \
  bash -c "! grep -q '^handeyed: calibration (command 42): ok' '$WORK/daemon.log'"
e2e_expect "the sender is logged escaped" grep -q 'x\\x0ahandeyed' "$WORK/daemon.log"
e2e_expect "no terminal escape in the log" bash -c "! grep -q \$'\\x1b' '$WORK/daemon.log'"

echo "-- a second instance"
"$BIN/handeyed" -c "$WORK/handeyed.conf" > "$WORK/second.log" 2>&1; rc=$?
cat "$WORK/second.log"
e2e_expect "exits 1" [ "$rc" -eq 1 ]
e2e_expect "names the running one's pid" grep -q "pid $DAEMON_PID" "$WORK/second.log"
e2e_expect "the first still answers" e2e_ctl --timeout 2 status

kill "$DAEMON_PID"; wait "$DAEMON_PID"; rc=$?
e2e_expect "SIGTERM: exit 0" [ "$rc" -eq 0 ]
[ "$E2E_FAILED" -eq 0 ] || { tail -n 30 "$WORK/daemon.log"; exit 1; }
