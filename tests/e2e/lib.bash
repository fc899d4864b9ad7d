# lib.bash: helpers shared by the daemon's end-to-end scripts (sourced, not
# run: tests/run.sh runs tests/e2e/*.sh only). The unmodified build/bin
# binaries are run: handeyed on a simulated session (camera replay backend),
# the tracker stream sent over real UDP by `handeye replay`, LCM on loopback
# multicast with ttl=0, handeyectl for commands.
B=${B:-build}
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
BIN=$ROOT/$B/bin
E2E_PIDS=()

# Ports of our own: several suites (and other helpers' daemons) run at once.
e2e_ports() {
	LCM_PORT=$((20000 + $$ % 5000))
	TRK_PORT=$((26000 + $$ % 5000))
	LCM_URL="udpm://239.255.76.67:$LCM_PORT?ttl=0"
}

# Loopback multicast route (root in CI); "File exists" is fine.
e2e_route() {
	ip route add 224.0.0.0/4 dev lo 2>/dev/null || ip route show 224.0.0.0/4 | grep -q 'dev lo' || {
		echo "e2e: no multicast route on lo (ip route add 224.0.0.0/4 dev lo needs root)"
		return 1
	}
}

e2e_cleanup() {
	local p
	for p in "${E2E_PIDS[@]}"; do kill "$p" 2>/dev/null; done
	for p in "${E2E_PIDS[@]}"; do wait "$p" 2>/dev/null; done
	E2E_PIDS=()
}

# e2e_session NAME ARGS...: a simulated session in $B/e2e/sessions/NAME,
# made once per set of arguments (the simulator is deterministic per seed).
e2e_session() {
	local name=$1; shift
	local dir=$ROOT/$B/e2e/sessions/$name
	if [ -f "$dir/truth.json" ] && [ "$(cat "$dir/.args" 2>/dev/null)" = "$*" ]; then
		SESSION=$dir; return 0
	fi
	rm -rf "$dir"; mkdir -p "$(dirname "$dir")"
	"$BIN/handeye" simulate "$dir" "$@" >/dev/null || { echo "e2e: simulate $name failed"; return 1; }
	echo "$*" > "$dir/.args"
	SESSION=$dir
}

# e2e_conf FILE SESSION [extra INI lines...]: a daemon configuration for a replay.
e2e_conf() {
	local f=$1 s=$2; shift 2
	mkdir -p "$WORK/state"
	{
		printf '[camera]\nsource = %s\nintrinsics = %s/camera.yaml\n' "$CAMERA_SOURCE" "$s"
		printf "width = %s\nheight = %s\n" "$(e2e_size "$s" image_width)" "$(e2e_size "$s" image_height)"
		printf '[tracker]\nsource = dtrack\nport = %d\nbind = 127.0.0.1\n' "$TRK_PORT"
		printf '[lcm]\nurl = %s\nstatus_hz = 4\ncommand_rate = 20\ncommand_burst = 20\n' "$LCM_URL"
		printf '[calibration]\nstate_dir = %s/state\nmin_window_s = 2\nwindow_s = 10\n' "$WORK"
		printf 'time_offset_range_s = 1.0\nsfm_threads = 2\n'
		printf '[daemon]\nstream_timeout_s = 3\n'
		local l; for l in "$@"; do printf '%s\n' "$l"; done
	} > "$f"
}

# Frame size of a session from its camera.yaml.
e2e_size() {
	sed -n "s/^$2: *\([0-9]*\).*/\1/p" "$1/camera.yaml" | head -n 1
}

# e2e_start CONF LOG: starts handeyed (pid in DAEMON_PID).
e2e_start() {
	"$BIN/handeyed" -c "$1" > "$2" 2>&1 &
	DAEMON_PID=$!
	E2E_PIDS+=("$DAEMON_PID")
}

# e2e_replay PCAP: sends the tracker recording to the daemon's port.
e2e_replay() {
	"$BIN/handeye" replay "$1" --to "127.0.0.1:$TRK_PORT" > "$WORK/replay.log" 2>&1 &
	E2E_PIDS+=("$!")
}

# e2e_ctl ARGS...: handeyectl on our LCM URL.
e2e_ctl() {
	"$BIN/handeyectl" --url "$LCM_URL" "$@"
}

# E2E_ASAN: 1 if the binaries are the AddressSanitizer build (make asan).
# How long a `calibrate --wait` may take: handeyectl's default (120 s), or
# 400 s under AddressSanitizer, where a solve has taken over 120 s on a slow
# spell of the machine.
E2E_ASAN=0
ldd "$BIN/handeyed" 2>/dev/null | grep -q libasan && E2E_ASAN=1
E2E_CAL_TIMEOUT=120
[ $E2E_ASAN = 1 ] && E2E_CAL_TIMEOUT=400

# e2e_wait_ready: until the daemon answers a status command (10 s at most).
e2e_wait_ready() {
	local i
	for i in $(seq 1 20); do
		e2e_ctl --timeout 0.5 status > /dev/null 2>&1 && return 0
		kill -0 "$DAEMON_PID" 2>/dev/null || { echo "e2e: handeyed exited"; return 1; }
	done
	echo "e2e: handeyed does not answer"; return 1
}

# e2e_json FILE EXPR: a Python expression over the JSON object d in FILE.
e2e_json() {
	/usr/bin/python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$1" "$2"
}

# e2e_check WHAT CONDITION-EXIT-STATUS: counts a failed expectation.
E2E_FAILED=0
e2e_expect() {
	local what=$1; shift
	if "$@"; then echo "  ok: $what"; else echo "  FAILED: $what"; E2E_FAILED=$((E2E_FAILED + 1)); fi
}
