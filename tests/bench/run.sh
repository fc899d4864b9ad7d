#!/usr/bin/env bash
# Runs every benchmark binary (build/bench/bench_*); each prints its own table.
# Arguments, if any, are substrings selecting benchmarks.
#
# Besides printing, each benchmark's output is recorded in
# $B/bench/results/NAME.md under a header saying when it ran, on what machine
# (nproc, CPU model, kernel, load average) and from which git commit; then
# $B/bench/RESULTS.md is rebuilt from every recorded benchmark. A run of a
# few benchmarks (BENCHES=...) replaces their sections only; every section
# keeps its own date and commit. The docs cite this file for the current
# numbers (README "Results at a glance", docs/measurements.md).
set -u
B=${B:-build}
cd "$(dirname "$0")/../.." || exit 2
OUT=$B/bench/results
mkdir -p "$OUT" || exit 2

cpu_model() {
	local m
	m=$(sed -n 's/^model name[[:space:]]*:[[:space:]]*//p' /proc/cpuinfo 2>/dev/null | head -n 1)
	[ -n "$m" ] || m=$(uname -m)
	printf '%s' "$m"
}
git_commit() {
	local c
	c=$(git rev-parse --short=12 HEAD 2>/dev/null) || { printf 'unknown (not a git checkout)'; return; }
	git diff --quiet HEAD -- 2>/dev/null || c="$c + uncommitted changes"
	printf '%s' "$c"
}
MACHINE="$(nproc) CPUs, $(cpu_model), Linux $(uname -r)"
COMMIT=$(git_commit)

rc=0
for b in "$B"/bench/bench_*; do
	[ -x "$b" ] || continue
	name=$(basename "$b")
	if [ $# -gt 0 ]; then
		ok=0; for p in "$@"; do case "$name" in *"$p"*) ok=1 ;; esac; done
		[ $ok -eq 1 ] || continue
	fi
	echo "## $name"
	tmp=$OUT/.$name.$$.tmp
	start=$(date -u '+%Y-%m-%d %H:%M:%S UTC')
	load=$(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null)
	t0=$(date +%s)
	"$b" | tee "$tmp.out"
	brc=${PIPESTATUS[0]}
	t1=$(date +%s)
	[ "$brc" -eq 0 ] || { echo "$name: exit status $brc"; rc=1; }
	echo
	{
		echo "## $name"
		echo
		echo "- ran: $start, $((t1 - t0)) s; load average at the start: ${load:-unknown}"
		echo "- machine: $MACHINE"
		echo "- commit: $COMMIT"
		echo "- exit status: $brc"
		echo
		cat "$tmp.out"
		echo
	} >"$tmp" && mv -f "$tmp" "$OUT/$name.md"
	rm -f "$tmp.out"
done

# RESULTS.md: every recorded benchmark, each with its own header.
{
	echo "# handeyed benchmark results"
	echo
	echo "Written by \`make bench\` (tests/bench/run.sh); last updated $(date -u '+%Y-%m-%d %H:%M:%S UTC')"
	echo "on $MACHINE, commit $COMMIT."
	echo "Each section below says when, where and from which commit it was measured"
	echo "(\`make bench BENCHES=NAME\` re-runs one). Floors are judged by the benchmark itself."
	echo
	for f in "$OUT"/bench_*.md; do
		[ -f "$f" ] && cat "$f"
	done
} >"$B/bench/RESULTS.md.$$.tmp" && mv -f "$B/bench/RESULTS.md.$$.tmp" "$B/bench/RESULTS.md"
echo "results: $B/bench/RESULTS.md"
exit $rc
