#!/usr/bin/python3
"""compare.py RESULT.json TRUTH.json: the daemon's published calibration
against the simulator's truth, with tolerances derived from noise.

The solver reports sigma as the expected error norm (INTERFACES.md:
sqrt of the trace of the covariance), computed from the residual noise of
this very data set: the simulation's pose noise (hand 0.1 mm / 0.05 deg per
pose), the SfM noise of the rendered frames, and the camera's 0.5 ms clock
jitter all enter through it. For a 3-D Gaussian error whose expected
norm is sigma, |e| > 5 sigma has probability ~1e-7 (chi, 3 dof), so the
tolerance is K_SIGMA = 5 times the reported sigma, plus the error floor the
reported sigma cannot see: the camera clock jitter for the offset (0.5 ms)
and the single-pose hand noise for rotation (0.05 deg) and translation
(0.1 mm). The table also prints error/sigma: if sigma is honest that ratio
is about 1 (the README records what we measured). Exit 1 if anything is
out of tolerance."""
import json
import math
import sys

K_SIGMA = 5.0
JITTER_S = 0.0005
HAND_ROT_DEG = 0.05
HAND_POS_MM = 0.1


def rot_angle_deg(qa, qb):
    dot = abs(sum(a * b for a, b in zip(qa, qb)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


def main():
    r = json.load(open(sys.argv[1]))
    t = json.load(open(sys.argv[2]))
    if r.get("status") != "ok":
        print("result status %s: %s" % (r.get("status"), r.get("reason")))
        return 1
    sig = r["sigma"]
    rows = []
    e_rot = rot_angle_deg(r["q_marker_camera"], t["q_marker_camera"])
    rows.append(("rotation (deg)", e_rot, sig["rot_deg"], HAND_ROT_DEG))
    e_t = 1000.0 * math.dist(r["t_marker_camera_m"], t["t_marker_camera_m"])
    rows.append(("translation (mm)", e_t, sig["trans_mm"], HAND_POS_MM))
    e_d = abs(r["time_offset_s"] - t["time_offset_s"])
    rows.append(("time offset (s)", e_d, sig.get("time_offset_s", 0.0), JITTER_S))
    if t.get("scale_m_per_eye_unit") is not None:
        e_s = abs(r["scale_m_per_eye_unit"] / t["scale_m_per_eye_unit"] - 1.0)
        rows.append(("scale (rel)", e_s, sig.get("scale_rel", 0.0), 0.0))
    else:
        # raw session: SfM picks the unit; the estimate must be positive and certain
        rows.append(("scale sigma (rel)", sig.get("scale_rel", 1.0), 0.01, 0.0))
        if not r["scale_m_per_eye_unit"] > 0:
            print("scale is not positive")
            return 1
    bad = 0
    print("%-20s %12s %12s %12s %10s" % ("quantity", "error", "sigma", "tolerance", "err/sigma"))
    for name, err, s, floor in rows:
        tol = K_SIGMA * s + floor
        flag = "" if err <= tol else "  OUT"
        bad += err > tol
        ratio = err / s if s > 0 else float("inf")
        print("%-20s %12.6g %12.6g %12.6g %10.2f%s" % (name, err, s, tol, ratio, flag))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
