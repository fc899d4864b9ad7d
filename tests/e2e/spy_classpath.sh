#!/usr/bin/env bash
# spy_classpath: handeye-spy's class path resolves every class that lcm.spy
# (Debian's lcm.jar) and our types refer to: jdeps --missing-deps lists none.
# Without jchart2d a double-click on a channel threw NoClassDefFoundError.
set -eu
B=${B:-build}
spy=$B/bin/handeye-spy
cp=$("$spy" --print-classpath)
IFS=: read -r -a jars <<<"$cp"
for j in "${jars[@]}"; do
	[ -f "$j" ] || { echo "spy_classpath: $j (on the class path) does not exist"; exit 1; }
done
missing=$(jdeps -cp "$cp" --missing-deps "${jars[0]}" "${jars[-1]}" 2>&1 || true)
if [ -n "$missing" ]; then
	echo "spy_classpath: classes lcm.spy needs are not on handeye-spy's class path:"
	echo "$missing" | head -n 20
	exit 1
fi
# and the plot class the issue saw missing loads from that class path
javap -cp "$cp" info.monitorenter.gui.chart.ITrace2D lcm.spy.ObjectPanel handeye.status_t >/dev/null
echo "spy_classpath: ${#jars[@]} jars, every class lcm.spy refers to resolves"
