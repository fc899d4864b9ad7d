#!/usr/bin/env bash
# Runs every Check suite (fork mode) and every end-to-end script, then prints
# one closing summary line "N passed, N failed" (counted in checks; an
# end-to-end script counts as one check). Exit status 1 if anything failed.
# Arguments, if any, are substrings: only suites whose name matches run.
set -u
B=${B:-build}
export B
export CK_FORK=yes CK_VERBOSITY=${CK_VERBOSITY:-normal}
cd "$(dirname "$0")/.." || exit 2
passed=0 failed=0 broken=() why=()
want() {
	[ $# -eq 1 ] && return 0
	local name=$1; shift
	for p in "$@"; do case "$name" in *"$p"*) return 0 ;; esac; done
	return 1
}
log=$(mktemp); trap 'rm -f "$log"' EXIT
for t in "$B"/tests/test_*; do
	[ -x "$t" ] || continue
	name=$(basename "$t")
	want "$name" "$@" || continue
	echo "== $name"
	t0=$SECONDS
	"$t" >"$log" 2>&1; rc=$?
	cat "$log"
	echo "$name: $((SECONDS - t0)) s"
	line=$(grep -E '^[0-9]+%: Checks: [0-9]+' "$log" | tail -n 1)
	if [ -n "$line" ]; then
		n=$(sed -E 's/.*Checks: ([0-9]+).*/\1/' <<<"$line")
		f=$(sed -E 's/.*Failures: ([0-9]+).*/\1/' <<<"$line")
		e=$(sed -E 's/.*Errors: ([0-9]+).*/\1/' <<<"$line")
		passed=$((passed + n - f - e)); failed=$((failed + f + e))
		if [ $((f + e)) -gt 0 ]; then
			broken+=("$name")
			mapfile -t -O "${#why[@]}" why < <(grep -E ':[FE]:' "$log" | head -n 5)
		fi
	fi
	if [ -z "$line" ] || { [ $rc -ne 0 ] && [ -n "$line" ] && [ $((f + e)) -eq 0 ]; }; then
		echo "$name: exit status $rc without a Check summary"
		failed=$((failed + 1)); broken+=("$name")
		mapfile -t -O "${#why[@]}" why < <(tail -n 5 "$log" | sed "s|^|$name: |")
	fi
done
for t in tests/e2e/*.sh; do
	[ -f "$t" ] || continue
	name=$(basename "$t" .sh)
	want "$name" "$@" || continue
	echo "== e2e $name"
	t0=$SECONDS
	B="$B" bash "$t" >"$log" 2>&1; rc=$?
	cat "$log"
	echo "e2e $name: $((SECONDS - t0)) s"
	if [ $rc -eq 0 ]; then
		echo "e2e $name: passed"; passed=$((passed + 1))
	else
		echo "e2e $name: FAILED"; failed=$((failed + 1)); broken+=("e2e:$name")
		mapfile -t -O "${#why[@]}" why < <(grep -E 'FAILED:' "$log" | head -n 5 | sed "s|^ *|$name: |")
		why+=("$name: exit status $rc")
	fi
done
# Repeated at the end, where a log cut to its tail (CI) still shows them.
[ ${#why[@]} -gt 0 ] && printf 'failed: %s\n' "${why[@]}"
[ ${#broken[@]} -gt 0 ] && echo "failing: ${broken[*]}"
echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ] && [ "$passed" -gt 0 ]
