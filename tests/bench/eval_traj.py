#!/usr/bin/python3
"""eval_traj.py: accuracy of an eye trajectory against a simulated session's
camera_truth.tum (T_tracker_camera, metric, camera clock).

  eval_traj.py SESSION EST.tum            (our TUM file)
  eval_traj.py SESSION --colmap images.txt (COLMAP text model; image names are
                                           the rgb/ file names, stamps from rgb.txt)

Prints one JSON object: frames (matched), ate_rel_pct (RMS of the camera
centres after a Sim(3) Umeyama alignment, percent of the true path length),
rot_mean_deg (mean angle of R_true^T R_align R_est after alignment),
rot_orient_deg (the same with R_align re-fitted on the orientations).
"""
import json
import sys

import numpy as np


def quat_to_R(qw, qx, qy, qz):
    q = np.array([qw, qx, qy, qz], float)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_tum(path):
    out = {}
    for line in open(path):
        f = line.split()
        if not f or f[0].startswith('#'):
            continue
        t = float(f[0])
        tx, ty, tz, qx, qy, qz, qw = map(float, f[1:8])
        out[round(t, 6)] = (quat_to_R(qw, qx, qy, qz), np.array([tx, ty, tz]))
    return out


def read_colmap(session, path):
    """images.txt: IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (world->camera)."""
    stamp = {}
    for line in open(session + '/rgb.txt'):
        f = line.split()
        if f and not f[0].startswith('#'):
            stamp[f[1].split('/')[-1]] = round(float(f[0]), 6)
    out = {}
    lines = [l for l in open(path) if not l.startswith('#')]
    for line in lines[0::2]:
        f = line.split()
        if len(f) < 10:
            continue
        Rcw = quat_to_R(*map(float, f[1:5]))
        tcw = np.array(list(map(float, f[5:8])))
        out[stamp[f[9].split('/')[-1]]] = (Rcw.T, -Rcw.T @ tcw)
    return out


def umeyama(A, B):
    """s, R, t minimising |B - (s R A + t)| (columns are points)."""
    ma, mb = A.mean(1, keepdims=True), B.mean(1, keepdims=True)
    a, b = A - ma, B - mb
    U, S, Vt = np.linalg.svd(b @ a.T / A.shape[1])
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (a * a).sum() * A.shape[1]
    return s, R, mb - s * R @ ma


def main():
    session = sys.argv[1]
    truth = read_tum(session + '/camera_truth.tum')
    est = read_colmap(session, sys.argv[3]) if sys.argv[2] == '--colmap' else read_tum(sys.argv[2])
    keys = sorted(k for k in est if k in truth)
    if len(keys) < 3:
        print(json.dumps({"frames": len(keys), "ate_rel_pct": None, "rot_mean_deg": None}))
        return
    A = np.array([est[k][1] for k in keys]).T
    B = np.array([truth[k][1] for k in keys]).T
    s, R, t = umeyama(A, B)
    err = B - (s * R @ A + t)
    allk = sorted(truth)
    C = np.array([truth[k][1] for k in allk])
    path = np.linalg.norm(np.diff(C, axis=0), axis=1).sum()
    ate = np.sqrt((err * err).sum(0).mean())
    rot = []
    for k in keys:
        M = truth[k][0].T @ R @ est[k][0]
        rot.append(np.degrees(np.arccos(np.clip((np.trace(M) - 1) / 2, -1, 1))))
    # the alignment's rotation re-fitted on the orientations (chordal mean)
    U, _, Vt = np.linalg.svd(sum(truth[k][0] @ est[k][0].T for k in keys))
    Ro = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    roto = []
    for k in keys:
        M = truth[k][0].T @ Ro @ est[k][0]
        roto.append(np.degrees(np.arccos(np.clip((np.trace(M) - 1) / 2, -1, 1))))
    print(json.dumps({"frames": len(keys), "frames_truth": len(allk),
                      "ate_rel_pct": 100 * ate / path, "ate_mm": 1000 * ate,
                      "path_mm": 1000 * path, "rot_mean_deg": float(np.mean(rot)),
                      "rot_orient_deg": float(np.mean(roto))}))


if __name__ == '__main__':
    main()
