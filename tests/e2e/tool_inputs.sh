#!/usr/bin/env bash
# End to end, the offline tool on broken and hostile inputs (issue 11): the
# unmodified build/bin/handeye on a small simulated session and damaged copies
# of its files. Bounds and rules: docs/offline-tool-bounds.md.
#  - a failed decode-tracker (--body absent, an unsupported link type, a
#    30-byte pcap) leaves an existing hand.tum byte for byte, with the
#    documented exit status and a reason naming the cause;
#  - endless or huge inputs (/dev/zero, a FIFO that never ends, a 100 MB
#    line, a 100 MB file of NULs) get an error within a second, in 400 MiB of
#    address space (ulimit -v; the binary maps ~230 MiB of shared libraries
#    before it reads a byte, the old reader grew to 2 GB on /dev/zero);
#  - a pcap cut mid-record: decode-tracker and calibrate both read the poses
#    up to the cut, count them and warn in the JSON;
#  - reasons: |k1| = 3e5 in camera.yaml, a timestamp of 1e308, unknown
#    options, and no stray library line on stderr (a truncated PNG frame).
set -u
. "$(dirname "$0")/lib.bash"
H=$BIN/handeye
WORK=$ROOT/$B/e2e/work/tool_inputs.$$
rm -rf "$WORK"; mkdir -p "$WORK"
PIDS=()
trap 'for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null; done; [ "${E2E_KEEP:-0}" = 1 ] || rm -rf "$WORK"' EXIT
E2E_FAILED=0
cd "$WORK" || exit 1

e2e_session tool_inputs --seed 3 --duration 6 --fps 15 --width 320 --height 240 || exit 1
S=$SESSION
PY=/usr/bin/python3

# bounded RUN: a command in 400 MiB of address space, killed after 5 s;
# sets rc, secs (wall time), and leaves stdout/stderr in out/err.
# Under AddressSanitizer (make asan) the binary reserves terabytes of shadow
# address space before main, so there the address-space bound is left out:
# the plain build (make test) is the one that checks the memory.
if ldd "$H" 2>/dev/null | grep -q libasan; then AS_LIMIT=unlimited; else AS_LIMIT=409600; fi
bounded() {
	local t0 t1
	t0=$(date +%s.%N)
	(ulimit -v $AS_LIMIT; exec timeout -s KILL 5 "$@") >out 2>err
	rc=$?
	t1=$(date +%s.%N)
	secs=$(echo "$t1 - $t0" | bc)
}
# within a second of reading: the wall time less the start-up of the binary
# (loading ~230 MiB of libraries takes a while on a loaded machine)
bounded "$H" solve --help
START=$secs
fast() { [ "$(echo "$secs - $START < 1.0" | bc)" = 1 ]; }
said() { grep -q -- "$1" err; }
json() { $PY -c "import json,sys; d=json.load(open('$1')); print($2)"; }

echo "-- decode-tracker failures leave hand.tum alone"
"$H" decode-tracker "$S/tracker.pcap" -o hand.tum >/dev/null || { echo "decode failed"; exit 1; }
cp hand.tum good.tum
"$H" decode-tracker "$S/tracker.pcap" --body 9 -o hand.tum >body9.json; rc=$?
e2e_expect "--body 9 absent: exit 1" [ "$rc" -eq 1 ]
e2e_expect "reason names body 9" [ "$(json body9.json '"body 9 is not tracked" in d["reason"]')" = True ]
e2e_expect "hand.tum untouched (--body 9)" cmp -s hand.tum good.tum
$PY - "$S/tracker.pcap" <<'PY'
import struct, sys
d = open(sys.argv[1], "rb").read()
h = bytearray(d); struct.pack_into("<I", h, 20, 105)  # LINKTYPE_IEEE802_11
open("wifi.pcap", "wb").write(h)
open("short.pcap", "wb").write(d[:30])
off, recs = 24, []
while off + 16 <= len(d):
    recs.append(off); off += 16 + struct.unpack_from("<I", d, off + 8)[0]
open("cut.pcap", "wb").write(d[:recs[int(len(recs) * 0.6)] + 16 + 5])  # inside a record
print(int(len(recs) * 0.6), file=open("cut.n", "w"))
PY
"$H" decode-tracker wifi.pcap -o hand.tum >/dev/null 2>err; rc=$?
e2e_expect "unsupported link type: exit 2" [ "$rc" -eq 2 ]
e2e_expect "reason names the link type" said "link type 105 (IEEE802_11) is not supported"
e2e_expect "hand.tum untouched (link type)" cmp -s hand.tum good.tum
"$H" decode-tracker short.pcap -o hand.tum >short.json; rc=$?
e2e_expect "30-byte pcap: exit 1" [ "$rc" -eq 1 ]
e2e_expect "reason: ends inside its first record" \
	[ "$(json short.json '"inside its first record" in d["reason"]')" = True ]
e2e_expect "hand.tum untouched (30 bytes)" cmp -s hand.tum good.tum
e2e_expect "no temporary file left" [ -z "$(ls hand.tum.tmp.* 2>/dev/null)" ]

echo "-- endless and huge inputs: an error within a second, little memory"
bounded "$H" solve --hand /dev/zero --eye good.tum
e2e_expect "solve --hand /dev/zero: exit 2 in ${secs}s" eval '[ "$rc" -eq 2 ] && fast && said "/dev/zero:1: NUL byte"'
mkfifo fifo
# writers of their own: killed after 10 s whatever happens
writer() { timeout -s KILL 10 sh -c "$1" >fifo 2>/dev/null & PIDS+=($!); }
writer 'while :; do echo "5 0 0 0 0 0 0 1"; done'
bounded "$H" solve --hand fifo --eye good.tum
e2e_expect "solve on a FIFO repeating a line: exit 2 in ${secs}s" eval '[ "$rc" -eq 2 ] && fast && said "lines in a row do not advance"'
kill "${PIDS[-1]}" 2>/dev/null
writer 'exec cat /dev/zero'
bounded "$H" solve --hand good.tum --eye fifo
e2e_expect "solve on a FIFO of NULs: exit 2 in ${secs}s" eval '[ "$rc" -eq 2 ] && fast && said "fifo:1: NUL byte"'
kill "${PIDS[-1]}" 2>/dev/null
writer "head -c 100000000 /dev/zero | tr '\\0' 7"
bounded "$H" solve --hand fifo --eye good.tum
e2e_expect "solve on a 100 MB line: exit 2 in ${secs}s" eval '[ "$rc" -eq 2 ] && fast && said "fifo:1: line longer than 1048576 bytes"'
kill "${PIDS[-1]}" 2>/dev/null
bounded "$H" decode-tracker /dev/zero -o z.tum
e2e_expect "decode-tracker /dev/zero: exit 2 in ${secs}s" eval '[ "$rc" -eq 2 ] && fast && said "not a regular file"'
truncate -s 100M zeros.bin
bounded "$H" decode-tracker zeros.bin -o z.tum
e2e_expect "decode-tracker on 100 MB of NULs: exit 2 in ${secs}s" eval '[ "$rc" -eq 2 ] && fast && said "neither a capture file"'
rm -f zeros.bin

echo "-- a pcap cut mid-record: poses up to the cut, counted, warned, for both commands"
"$H" decode-tracker cut.pcap -o cut.tum >cut.json; rc=$?
n=$(cat cut.n)
e2e_expect "decode-tracker: ok" [ "$rc" -eq 0 ]
e2e_expect "decode-tracker: $n poses up to the cut" [ "$(json cut.json 'd["poses_written"]')" = "$n" ]
e2e_expect "decode-tracker: truncated and warned" \
	[ "$(json cut.json 'd["truncated"] and "cut inside a record" in d["warning"]')" = True ]
mkdir cutsession
cp -r "$S/rgb" "$S/rgb.txt" "$S/camera.yaml" cutsession/
cp cut.pcap cutsession/tracker.pcap
"$H" calibrate cutsession --no-refine >cal.json 2>cal.err; rc=$?
e2e_expect "calibrate reads the cut pcap (exit 0/1, not 2): $rc" [ "$rc" -le 1 ]
e2e_expect "calibrate: $n poses, warned" \
	[ "$(json cal.json 'd["hand"]["poses"] == '"$n"' and "cut inside a record" in d["hand"]["warning"]')" = True ]

echo "-- reasons"
mkdir k1session
cp -r "$S/rgb" "$S/rgb.txt" k1session/
sed 's/-2.9999999999999999e-01/3.0e+05/' "$S/camera.yaml" >k1session/camera.yaml
grep -q '3.0e+05' k1session/camera.yaml || echo "  (camera.yaml layout changed: k1 not replaced)"
"$H" sfm k1session >/dev/null 2>err; rc=$?
e2e_expect "|k1| = 3e5 refused (exit 2)" [ "$rc" -eq 2 ]
e2e_expect "the reason names the distortion" said "camera.yaml: distortion k1 300000"
"$H" sfm "$S" -o eye_ok.tum >/dev/null 2>err; rc=$?
e2e_expect "the session's own camera.yaml (k1 -0.3) is accepted" [ "$rc" -eq 0 ]
e2e_expect "sfm: nothing on stderr" [ ! -s err ]
$PY - good.tum <<'PY'
import sys
lines = [l for l in open(sys.argv[1]) if not l.startswith("#")]
f = lines[10].split(); f[0] = "1e308"; lines[10] = " ".join(f) + "\n"
open("spike.tum", "w").writelines(lines)
PY
"$H" solve --hand spike.tum --eye eye_ok.tum >/dev/null 2>err; rc=$?
e2e_expect "timestamp 1e308: exit 2 naming file and line" eval '[ "$rc" -eq 2 ] && said "spike.tum:11: timestamp beyond"'
mkdir rgbspike
cp -r "$S/rgb" "$S/camera.yaml" rgbspike/
awk '!/^#/ && ++n == 5 {$1 = "1e308"} {print}' "$S/rgb.txt" >rgbspike/rgb.txt
"$H" sfm rgbspike >/dev/null 2>err; rc=$?
e2e_expect "rgb.txt timestamp 1e308: exit 2 naming the line" eval '[ "$rc" -eq 2 ] && said "rgb.txt:[0-9]*: timestamp beyond"'
for c in solve decode-tracker sfm calibrate simulate record; do
	"$H" $c --frobnicate x >/dev/null 2>err; rc=$?
	e2e_expect "$c --frobnicate: exit 2, 'unknown option --frobnicate'" eval '[ "$rc" -eq 2 ] && said "unknown option --frobnicate"'
done
mkdir pngsession
cp -r "$S/rgb" "$S/rgb.txt" "$S/camera.yaml" pngsession/
f=$(awk '!/^#/ {print $2; exit}' pngsession/rgb.txt)
head -c 300 "$S/$f" >"pngsession/$f"
"$H" sfm pngsession >/dev/null 2>err; rc=$?
e2e_expect "truncated PNG: exit 2" [ "$rc" -eq 2 ]
e2e_expect "one line on stderr, naming the frame" eval '[ "$(wc -l <err)" -eq 1 ] && said "rgb.txt:[0-9]*: $f: not a decodable image"'
cat err

echo "tool_inputs: $E2E_FAILED failed"
[ "$E2E_FAILED" -eq 0 ]
