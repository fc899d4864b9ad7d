#!/usr/bin/env bash
# layout.sh: the solver library knows no device and no session. Nothing that
# solver/ compiles may include a header of drivers/ or sim/ (the simulator
# and the drivers may use the solver, not the other way round).
#
# Two independent checks, so that neither an include path trick (-Idrivers
# lets "dtrack.h" resolve without its directory) nor a missing build hides a
# breach:
#  1. the compiler's own dependency lists (build/obj/solver/**/*.d, written by
#     -MMD for every object of libhesolver) name no file below drivers/ or
#     sim/; every solver source must have its list;
#  2. no #include line of solver/ names a header that exists in drivers/ or
#     sim/ (by its path or by its bare name).
set -u
cd "$(dirname "$0")/../.." || exit 2
B=${B:-build}
fail=0
srcs=$(find solver -name '*.cc' -o -name '*.c' | sort)
[ -n "$srcs" ] || { echo "layout: no solver sources found"; exit 1; }
for s in $srcs; do
	d="$B/obj/${s%.*}.d"
	if [ ! -f "$d" ]; then
		echo "layout: $d missing (build libhesolver first)"; fail=1; continue
	fi
	bad=$(tr ' \\' '\n\n' <"$d" | grep -E '^(\./)?(drivers|sim)/' | sort -u)
	if [ -n "$bad" ]; then
		echo "layout: $s includes, through the compiler's dependency list:"
		echo "$bad" | sed 's/^/    /'
		fail=1
	fi
done
names=$(cd drivers && ls *.h *.hh 2>/dev/null; cd ../sim && ls *.h *.hh 2>/dev/null)
while IFS= read -r line; do
	[ -n "$line" ] || continue
	file=${line%%:*}
	inc=$(sed -E 's/.*#[[:space:]]*include[[:space:]]*["<]([^">]*)[">].*/\1/' <<<"${line#*:}")
	case "$inc" in
	drivers/* | sim/*) echo "layout: $file includes $inc"; fail=1; continue ;;
	esac
	base=$(basename "$inc")
	if [ ! -e "solver/$inc" ] && [ ! -e "$(dirname "$file")/$inc" ] && grep -qxF "$base" <<<"$names"; then
		echo "layout: $file includes $inc, a header of drivers/ or sim/"; fail=1
	fi
done < <(grep -rnE '^[[:space:]]*#[[:space:]]*include' solver --include='*.c' --include='*.cc' \
	--include='*.h' --include='*.hh' | sed -E 's/^([^:]*):[0-9]+:/\1:/')
[ $fail -eq 0 ] && echo "layout: $(wc -w <<<"$srcs") solver sources include nothing of drivers/ or sim/"
exit $fail
