#!/usr/bin/env bash
# peers_colmap.sh: COLMAP 3.8 (CPU) on the bench_sfm sessions, side by side
# with `handeye sfm`; prints one table. Run by `make bench-peers` (minutes to
# tens of minutes per session: COLMAP is exhaustive where we are sequential).
#
#   peers_colmap.sh [SESSION...]   default: every session bench_sfm made
#
# For each session, two COLMAP runs:
#   known  intrinsics of camera.yaml as FULL_OPENCV (k1 k2 p1 p2 k3, k4..k6 = 0),
#          principal point shifted by +0.5 px (COLMAP puts the first pixel's
#          centre at (0.5, 0.5), OpenCV at (0, 0)), never refined;
#   self   SIMPLE_RADIAL, focal length and k refined (COLMAP's default
#          self-calibration from its 1.2 max(w, h) prior), like our
#          `--no-camera`.
# Pipeline: feature_extractor (SiftExtraction.use_gpu 0), sequential_matcher
# (SiftMatching.use_gpu 0), mapper, model_converter to TXT; the largest model
# is evaluated by eval_traj.py (Sim(3) Umeyama alignment on camera_truth.tum).
set -u
B=${B:-build}
cd "$(dirname "$0")/../.." || exit 2
if ! command -v colmap >/dev/null; then
	echo "bench-peers: colmap not installed (apt-get install colmap); nothing to compare"
	exit 0
fi
work=$B/bench/colmap
mkdir -p "$work"
sessions=("$@")
[ ${#sessions[@]} -eq 0 ] && sessions=("$B"/bench/sessions/*/)
eval_py=tests/bench/eval_traj.py

yaml_params() { # camera.yaml -> "fx,fy,cx+0.5,cy+0.5,k1,k2,p1,p2,k3,0,0,0"
	/usr/bin/python3 - "$1" <<'PY'
import cv2, sys
fs = cv2.FileStorage(sys.argv[1], cv2.FILE_STORAGE_READ)
K = fs.getNode("camera_matrix").mat(); D = list(fs.getNode("distortion_coefficients").mat().ravel())
D = (D + [0.0] * 8)[:8]
print(",".join("%.10g" % v for v in [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5,
                                     D[0], D[1], D[2], D[3], D[4], D[5], D[6], D[7]]))
PY
}

# run_colmap SESSION MODE OUTDIR: prints "seconds"
run_colmap() {
	local s=$1 mode=$2 out=$3
	rm -rf "$out"; mkdir -p "$out/sparse"
	local cam=(--ImageReader.single_camera 1)
	local ba=()
	if [ "$mode" = known ]; then
		cam+=(--ImageReader.camera_model FULL_OPENCV --ImageReader.camera_params "$(yaml_params "$s/camera.yaml")")
		ba=(--Mapper.ba_refine_focal_length 0 --Mapper.ba_refine_principal_point 0 --Mapper.ba_refine_extra_params 0)
	else
		cam+=(--ImageReader.camera_model SIMPLE_RADIAL)
	fi
	local t0=$(date +%s.%N)
	colmap feature_extractor --database_path "$out/db.db" --image_path "$s/rgb" "${cam[@]}" \
		--SiftExtraction.use_gpu 0 >"$out/log" 2>&1 &&
	colmap sequential_matcher --database_path "$out/db.db" --SiftMatching.use_gpu 0 >>"$out/log" 2>&1 &&
	colmap mapper --database_path "$out/db.db" --image_path "$s/rgb" --output_path "$out/sparse" \
		"${ba[@]}" >>"$out/log" 2>&1
	local t1=$(date +%s.%N)
	# the model with the most images
	local best="" n=0
	for m in "$out"/sparse/*/; do
		[ -d "$m" ] || continue
		colmap model_converter --input_path "$m" --output_path "$m" --output_type TXT >>"$out/log" 2>&1
		local k=$(grep -vc '^#' "$m/images.txt"); k=$((k / 2))
		[ "$k" -gt "$n" ] && { n=$k; best=$m; }
	done
	echo "$(echo "$t1 - $t0" | bc) $best"
}

printf "%-22s %-12s %8s %6s %9s %8s %9s\n" session method wall_s frames ate_pct rot_deg rot_o_deg
for s in "${sessions[@]}"; do
	s=${s%/}
	name=$(basename "$s")
	for mode in known self; do
		read -r secs model < <(run_colmap "$s" $mode "$work/$name-$mode")
		if [ -n "$model" ]; then
			js=$(/usr/bin/python3 $eval_py "$s" --colmap "$model/images.txt")
		else
			js='{"frames": 0, "ate_rel_pct": null, "rot_mean_deg": null}'
		fi
		/usr/bin/python3 -c 'import json,sys; j=json.loads(sys.argv[1]); f=lambda v: "%.4f"%v if v is not None else "-"
print("%-22s %-12s %8.1f %6d %9s %8s %9s" % (sys.argv[2], "colmap-"+sys.argv[3], float(sys.argv[4]), j["frames"], f(j["ate_rel_pct"]), f(j["rot_mean_deg"]), f(j.get("rot_orient_deg"))))' "$js" "$name" $mode "$secs"
		# ours, same session, same intrinsics handling
		flag=""; [ $mode = self ] && flag=--no-camera
		t0=$(date +%s.%N)
		$B/bin/handeye sfm "$s" -o "$work/$name-$mode.tum" $flag >"$work/$name-$mode.json" 2>/dev/null
		t1=$(date +%s.%N)
		js=$(/usr/bin/python3 $eval_py "$s" "$work/$name-$mode.tum")
		/usr/bin/python3 -c 'import json,sys; j=json.loads(sys.argv[1]); f=lambda v: "%.4f"%v if v is not None else "-"
print("%-22s %-12s %8.1f %6d %9s %8s %9s" % (sys.argv[2], "ours-"+sys.argv[3], float(sys.argv[4]), j["frames"], f(j["ate_rel_pct"]), f(j["rot_mean_deg"]), f(j.get("rot_orient_deg"))))' "$js" "$name" $mode "$(echo "$t1 - $t0" | bc)"
	done
done
