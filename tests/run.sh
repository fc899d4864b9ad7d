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
passed=0 failed=0 broken=()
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
	"$t" >"$log" 2>&1; rc=$?
	cat "$log"
	line=$(grep -E '^[0-9]+%: Checks: [0-9]+' "$log" | tail -n 1)
	if [ -n "$line" ]; then
		n=$(sed -E 's/.*Checks: ([0-9]+).*/\1/' <<<"$line")
		f=$(sed -E 's/.*Failures: ([0-9]+).*/\1/' <<<"$line")
		e=$(sed -E 's/.*Errors: ([0-9]+).*/\1/' <<<"$line")
		passed=$((passed + n - f - e)); failed=$((failed + f + e))
		[ $((f + e)) -gt 0 ] && broken+=("$name")
	fi
	if [ -z "$line" ] || { [ $rc -ne 0 ] && [ -n "$line" ] && [ $((f + e)) -eq 0 ]; }; then
		echo "$name: exit status $rc without a Check summary"
		failed=$((failed + 1)); broken+=("$name")
	fi
done
for t in tests/e2e/*.sh; do
	[ -f "$t" ] || continue
	name=$(basename "$t" .sh)
	want "$name" "$@" || continue
	echo "== e2e $name"
	if B="$B" bash "$t"; then
		echo "e2e $name: passed"; passed=$((passed + 1))
	else
		echo "e2e $name: FAILED"; failed=$((failed + 1)); broken+=("e2e:$name")
	fi
done
[ ${#broken[@]} -gt 0 ] && echo "failing: ${broken[*]}"
echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ] && [ "$passed" -gt 0 ]
