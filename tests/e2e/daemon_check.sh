#!/usr/bin/env bash
# End to end: the live consistency check (docs/check.md) of the unmodified
# handeyed on a simulated 75 s session whose X turns by 5 deg about the
# camera's x axis 58 s after the first frame (`handeye simulate --slip-deg 5
# --slip-at 58 --slip-axis 1,0,0`; truth.json "slip"). Camera replay backend, the
# tracker.pcap over real UDP, LCM on loopback. Checks:
#  - `calibrate --wait --window 10` at about 12 s gives a valid calibration;
#  - until the slip the check never reports "inconsistent" and the
#    calibration stays valid (the consistent part);
#  - within the window's span (window x the samples' spacing, measured from
#    the window's filling: 12 s with the defaults on an idle machine) plus
#    2 s of the slip (the session moves throughout) the status says
#    "inconsistent", the calibration is no longer valid, its note names the
#    live check, and the daemon log says it was invalidated;
#    (issue 13's floor, a 1 deg slip within 10 s, is bench_check's: not met
#    today, docs/check.md);
#  - the status carries the check's fields (samples, disagreement, sigma,
#    threshold, a CPU share between 0 and 1). The 5 % floor of the check's
#    CPU share is judged by bench_check (make bench), not here: a timed
#    floor in a test fails with the machine's speed (this VM's varies by
#    70 % within seconds, and the whole suite runs beside it), which is why
#    the project keeps speed floors in benchmarks.
set -u
. "$(dirname "$0")/lib.bash"
e2e_ports
e2e_route || exit 1
WORK=$ROOT/$B/e2e/work/check.$$
rm -rf "$WORK"; mkdir -p "$WORK"
trap 'e2e_cleanup; [ "${E2E_KEEP:-0}" = 1 ] || rm -rf "$WORK"' EXIT

SLIP_AT=58
# Under AddressSanitizer (make asan) the solve and the check run several times
# slower: the calibration may come too late to judge the timing before the
# slip, and the check's CPU share is the sanitizer's. There the daemon still
# runs the whole session with the check (memory errors abort it), but the
# timing and CPU expectations are judged only where they can be; the plain
# build (make test) judges them all.
ASAN=$E2E_ASAN
CAL_TIMEOUT=60
[ $ASAN = 1 ] && CAL_TIMEOUT=300
e2e_session slip --seed 7 --duration 75 --fps 15 --slip-deg 5 --slip-at $SLIP_AT --slip-axis 1,0,0 || exit 1
CAMERA_SOURCE="replay:$SESSION"
# pipeline = 0: this test is the check's. With the pipelined tracker too,
# the replay camera's PNG decoding, the tracker and the check share the two
# cores for the whole 75 s session, and on a slow run the 5 deg slip was
# found after the 14 s of the expectation (statistic 33 of 45 when the
# replay ended); the pipelined path is daemon_calibrate's and daemon_mjpeg's.
e2e_conf "$WORK/handeyed.conf" "$SESSION" "[calibration]" "pipeline = 0"

echo "session $SESSION, LCM $LCM_URL, tracker port $TRK_PORT"
e2e_start "$WORK/handeyed.conf" "$WORK/daemon.log"
e2e_replay "$SESSION/tracker.pcap"
T0=$(date +%s.%N)
e2e_wait_ready || { cat "$WORK/daemon.log"; exit 1; }
sleep 11
e2e_ctl --timeout $CAL_TIMEOUT calibrate --wait --window 10 > "$WORK/result.json"
e2e_expect "calibration ok" [ "$(e2e_json "$WORK/result.json" 'd["status"]')" = ok ]

# poll the status once a second until the replay is over; note the time of each
elapsed() { /usr/bin/python3 -c "import sys,time; print('%.1f' % (time.time() - float(sys.argv[1])))" "$T0"; }
: > "$WORK/states.txt"
for i in $(seq 1 80); do
	t=$(elapsed)
	e2e_ctl status > "$WORK/st.json" 2>/dev/null || continue
	st=$(e2e_json "$WORK/st.json" 'd["check"]["state"]')
	valid=$(e2e_json "$WORK/st.json" 'd["calibration"]["valid"]')
	echo "$t $st $valid $(e2e_json "$WORK/st.json" '"%d %.3f %.3f %.1f %.1f %.4f" % (d["check"]["samples"], d["check"]["disagreement_deg"], d["check"]["sigma_deg"], d["check"]["statistic"], d["check"]["threshold"], d["check"]["cpu_share"])')" >> "$WORK/states.txt"
	cp "$WORK/st.json" "$WORK/last.json"
	[ "$st" = inconsistent ] && break
	awk -v t="$t" 'BEGIN { exit !(t > 80) }' && break
	sleep 1
done
cat "$WORK/states.txt"
t_cal=$(awk '$3 == "True" { print $1; exit }' "$WORK/states.txt")
if [ $ASAN = 1 ] && ! awk -v t="${t_cal:-1e9}" -v s=$SLIP_AT 'BEGIN { exit !(t < s - 20) }'; then
	echo "sanitizer build: the calibration was valid only at ${t_cal:-never} s, too late to judge"
	echo "the check before and after the slip at ${SLIP_AT} s (make test judges it)"
	e2e_expect "the daemon ran the session with the check" kill -0 "$DAEMON_PID"
	exit $((E2E_FAILED > 0))
fi
# the replay started with the daemon (within a second): session time ~ elapsed time
e2e_expect "no inconsistency before the slip (${SLIP_AT} s)" \
	awk -v s=$SLIP_AT '$1 < s && $2 == "inconsistent" { bad = 1 } END { exit bad }' "$WORK/states.txt"
e2e_expect "the check reported consistent before the slip" \
	awk -v s=$SLIP_AT '$1 < s && $2 == "consistent" { ok = 1 } END { exit !ok }' "$WORK/states.txt"
first=$(awk '$2 == "inconsistent" { print $1; exit }' "$WORK/states.txt")
echo "slip at ${SLIP_AT} s, first inconsistent status at ${first:-never} s"
# The check's window spans its number of samples times their spacing: 0.5 s
# at most often (interval_s), longer on a machine too busy to sample at that
# rate. The spacing is measured here from the window's filling after the
# calibration (samples against time), so the limit follows the check's own
# sampling: a full window of samples after the slip, plus 2 s.
span=$(awk '$4 + 0 > 0 && !t0 { t0 = $1; s0 = $4 } $4 + 0 > m { m = $4 + 0; tm = $1 }
	END { dt = (m > s0) ? (tm - t0) / (m - s0) : 0.5; if (dt < 0.5) dt = 0.5; printf "%.1f", m * dt }' "$WORK/states.txt")
echo "the check's window spans ${span} s of samples here"
e2e_expect "inconsistent within the window's span + 2 s of the slip" \
	awk -v f="${first:-1e9}" -v s=$SLIP_AT -v w="$span" 'BEGIN { exit !(f >= s && f <= s + w + 2) }'
e2e_expect "calibration no longer valid" [ "$(e2e_json "$WORK/last.json" 'd["calibration"]["valid"]')" = False ]
e2e_expect "its note names the live check" \
	bash -c "grep -q 'live check' <<<\"\$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))[\"calibration\"][\"note\"])' '$WORK/last.json')\""
grep -q "live check: the camera turned by .*; the calibration is now invalid" "$WORK/daemon.log"
e2e_expect "the invalidation is logged" [ $? -eq 0 ]
e2e_expect "check CPU share reported (0 < share < 1)" \
	awk '{ if ($9 + 0 > m) m = $9 + 0 } END { exit !(m > 0 && m < 1) }' "$WORK/states.txt"
echo "check CPU share, largest 5 s span: $(awk '{ if ($9 + 0 > m) m = $9 + 0 } END { printf "%.1f %%", 100 * m }' "$WORK/states.txt") (floor 5 %: bench_check)"
[ "$E2E_FAILED" -eq 0 ] || { echo "--- daemon log"; cat "$WORK/daemon.log"; }
exit $((E2E_FAILED > 0))
