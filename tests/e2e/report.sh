#!/usr/bin/env bash
# End to end: the calibration report (report/report.h, docs/report.md).
#  - `handeye calibrate SESSION --report DIR` on a small simulated session
#    (exit 0) and on one whose tracker is too noisy for the gate (exit 1,
#    rejected) writes DIR/index.html, result.json (the same status as the
#    printed JSON) and the marker file;
#  - the page is self-contained: no script, no link, no remote or file
#    reference of any kind (only the SVG's own url(#clip) references);
#  - in headless Chromium every figure of the page renders: each <svg> has a
#    non-empty box and non-empty content, the data figures draw the streams
#    in their colours and enough marks; the verdict is at the top with the
#    status's class, and a rejected page shows its reason; the screenshot of
#    the page is not blank (checked by tests/e2e/report_probe.py);
#  - `handeye solve --report` replaces a report in place, and refuses (exit
#    2, nothing touched) a directory that is not a report.
# Only the browser checks are skipped, with a message, when Chromium cannot
# run at all.
set -u
. "$(dirname "$0")/lib.bash"
WORK=$ROOT/$B/e2e/work/report.$$
rm -rf "$WORK"; mkdir -p "$WORK"
trap '[ "${E2E_KEEP:-0}" = 1 ] || rm -rf "$WORK"' EXIT
PROBE=$ROOT/tests/e2e/report_probe.py
SMALL=(--duration 6 --fps 15 --width 320 --height 240 --threads 2)

e2e_session report-good --seed 11 "${SMALL[@]}" || exit 1
GOOD=$SESSION
# 3 mm and 1 deg of tracker noise per pose: sigma beyond the gate's limits
e2e_session report-noisy --seed 12 "${SMALL[@]}" --hand-noise 3,1 || exit 1
NOISY=$SESSION

# calibrate NAME SESSION EXPECTED_EXIT: the report in $WORK/NAME
calibrate() {
	local name=$1 session=$2 want=$3 rc
	"$BIN/handeye" calibrate "$session" --threads 2 --report "$WORK/$name" \
		> "$WORK/$name.json" 2> "$WORK/$name.err"
	rc=$?
	cat "$WORK/$name.err"
	e2e_expect "$name: calibrate exit $want" [ "$rc" -eq "$want" ]
	e2e_expect "$name: index.html, result.json and the marker written" \
		[ -s "$WORK/$name/index.html" -a -s "$WORK/$name/result.json" -a -f "$WORK/$name/.handeye-report" ]
	e2e_expect "$name: result.json has the printed status" [ \
		"$(e2e_json "$WORK/$name/result.json" 'd["status"]')" = \
		"$(e2e_json "$WORK/$name.json" 'd["status"]')" ]
	e2e_expect "$name: no temporary directory left" \
		[ -z "$(find "$WORK" -maxdepth 1 -name ".$name.tmp-*")" ]
}
calibrate good "$GOOD" 0
calibrate noisy "$NOISY" 1
e2e_expect "noisy: rejected" [ "$(e2e_json "$WORK/noisy.json" 'd["status"]')" = rejected ]

for name in good noisy; do
	/usr/bin/python3 "$PROBE" static "$WORK/$name/index.html"
	e2e_expect "$name: page is self-contained" [ $? -eq 0 ]
done

# handeye solve --report replaces a report in place and refuses anything else
"$BIN/handeye" solve --hand "$GOOD/hand.tum" --eye "$GOOD/camera_truth.tum" --scale fixed \
	--report "$WORK/good" > "$WORK/solve.json" 2> "$WORK/solve.err"
e2e_expect "solve --report over the calibrate report: exit 0" [ $? -eq 0 ]
e2e_expect "the report was replaced (solve's source)" grep -q 'by handeye solve' "$WORK/good/index.html"
e2e_expect "only the report's files in it" [ "$(ls -A "$WORK/good" | sort | tr '\n' ' ')" = ".handeye-report index.html result.json " ]
mkdir -p "$WORK/notareport"; echo keep > "$WORK/notareport/notes.txt"
"$BIN/handeye" solve --hand "$GOOD/hand.tum" --eye "$GOOD/camera_truth.tum" \
	--report "$WORK/notareport" > /dev/null 2> "$WORK/refuse.err"
e2e_expect "solve --report into a foreign directory: exit 2" [ $? -eq 2 ]
e2e_expect "the refusal names the directory" grep -q "notareport: exists and is not a calibration report" "$WORK/refuse.err"
e2e_expect "the foreign directory is untouched" [ "$(ls -A "$WORK/notareport")" = notes.txt ]
"$BIN/handeye" calibrate "$GOOD" --report "$WORK/no/such/parent" > /dev/null 2> "$WORK/parent.err"
e2e_expect "calibrate --report under a missing parent: exit 2 before any work" [ $? -eq 2 ]
cat "$WORK/parent.err"

# the browser: every figure renders
if ! command -v chromium > /dev/null; then
	echo "report: SKIP the browser checks: chromium is not installed (tools/deps.sh installs it)"
	exit $((E2E_FAILED > 0))
fi
export HOME=$WORK/home; mkdir -p "$HOME"
CHROME=(chromium --headless --no-sandbox --disable-gpu --hide-scrollbars
	--user-data-dir="$WORK/chrome" --no-first-run --disable-extensions)
if ! timeout 120 "${CHROME[@]}" --dump-dom about:blank > /dev/null 2> "$WORK/chrome-probe.err"; then
	tail -n 5 "$WORK/chrome-probe.err"
	echo "report: SKIP the browser checks: chromium cannot run here"
	exit $((E2E_FAILED > 0))
fi
# The same calibrate report again (solve replaced the good one above).
calibrate good "$GOOD" 0
for name in good noisy; do
	/usr/bin/python3 "$PROBE" instrument "$WORK/$name/index.html" "$WORK/$name-probe.html"
	timeout 120 "${CHROME[@]}" --window-size=1000,1400 --dump-dom \
		"file://$WORK/$name-probe.html" > "$WORK/$name-dom.html" 2> "$WORK/$name-chrome.err"
	e2e_expect "$name: chromium --dump-dom ran" [ $? -eq 0 ]
	timeout 120 "${CHROME[@]}" --window-size=1000,4600 --screenshot="$WORK/$name.png" \
		"file://$WORK/$name/index.html" > /dev/null 2>> "$WORK/$name-chrome.err"
	e2e_expect "$name: chromium --screenshot ran" [ $? -eq 0 ]
	status=$(e2e_json "$WORK/$name.json" 'd["status"]')
	/usr/bin/python3 "$PROBE" check "$WORK/$name-dom.html" "$WORK/$name.png" "$status"
	e2e_expect "$name: every figure renders" [ $? -eq 0 ]
done
[ -n "${REPORT_KEEP_PNG:-}" ] && cp "$WORK"/good.png "$WORK"/noisy.png "$REPORT_KEEP_PNG"/
exit $((E2E_FAILED > 0))
