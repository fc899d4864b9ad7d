#!/usr/bin/env bash
# Runs every benchmark binary (build/bench/bench_*); each prints its own table.
# Arguments, if any, are substrings selecting benchmarks.
set -u
B=${B:-build}
cd "$(dirname "$0")/../.." || exit 2
rc=0
for b in "$B"/bench/bench_*; do
	[ -x "$b" ] || continue
	name=$(basename "$b")
	if [ $# -gt 0 ]; then
		ok=0; for p in "$@"; do case "$name" in *"$p"*) ok=1 ;; esac; done
		[ $ok -eq 1 ] || continue
	fi
	echo "## $name"
	"$b" || { echo "$name: exit status $?"; rc=1; }
	echo
done
exit $rc
