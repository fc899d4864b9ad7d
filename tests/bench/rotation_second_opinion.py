#!/usr/bin/python3
"""A second opinion on a session's hand-eye rotation, without our SfM.

usage: rotation_second_opinion.py SESSION HAND.tum [--gap N] [--x RESULT.json] [--centre]

Frames N apart (default 4) are tracked with OpenCV alone (Shi-Tomasi corners,
pyramidal KLT forward and back), undistorted with SESSION/camera.yaml, and
their relative rotation taken from the essential matrix (RANSAC, recoverPose).
The tracker's relative rotation over the same interval (HAND.tum, slerp) is
paired with it for each time offset d of a grid (camera stamp t <-> tracker
t + d, INTERFACES.md); R_X of T_marker_camera follows from R_A R_X = R_X R_B,
first linearly (quaternions, SVD), then by iteratively reweighted Gauss-Newton
on the rotation residuals (L1-like weights). The offset with the smallest
median residual is kept. Nothing of the product is used but the decoded hand
stream; nothing is taken from truth.json (it is only compared with).

Prints one JSON line: the estimate, its median residual, the offset, its
block-jackknife sigma (10 time blocks of the pairs), and its
angle to truth.json's rotation and to --x's T_marker_camera where given.
"""
import json
import os
import sys

import cv2
import numpy as np


def q2m(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def m2q(R):  # (w, x, y, z)
    r = log(R)
    a = np.linalg.norm(r)
    if a < 1e-12:
        return np.array([1.0, 0, 0, 0])
    return np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * r / a])


def log(R):
    return cv2.Rodrigues(np.ascontiguousarray(R, dtype=float))[0].ravel()


def exp(r):
    return cv2.Rodrigues(np.asarray(r, float).reshape(3, 1))[0]


def qleft(q):
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def qright(q):
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, z, -y], [y, -z, w, x], [z, y, -x, w]])


def angle_deg(R):
    return float(np.degrees(np.linalg.norm(log(R))))


def image_rotations(session, gap, centre):
    fs = cv2.FileStorage(os.path.join(session, "camera.yaml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat()
    if K is None:
        sys.exit("rotation_second_opinion: %s/camera.yaml has no camera_matrix" % session)
    if dist is None:
        dist = np.zeros(5)
    if centre:
        w = fs.getNode("image_width").real()
        h = fs.getNode("image_height").real()
        K = K.copy()
        K[0, 2], K[1, 2] = 0.5 * (w - 1), 0.5 * (h - 1)
    frames = []
    for line in open(os.path.join(session, "rgb.txt")):
        if line.startswith("#") or not line.strip():
            continue
        t, name = line.split()[:2]
        frames.append((float(t), os.path.join(session, name)))
    out = []
    for i in range(0, len(frames) - gap, 2):
        ta, fa = frames[i]
        tb, fb = frames[i + gap]
        a = cv2.imread(fa, cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(fb, cv2.IMREAD_GRAYSCALE)
        if a is None or b is None:
            continue
        p = cv2.goodFeaturesToTrack(a, 800, 0.01, 10)
        if p is None or len(p) < 50:
            continue
        q, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, winSize=(21, 21), maxLevel=4)
        pb, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, q, None, winSize=(21, 21), maxLevel=4)
        ok = (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm(pb - p, axis=2).ravel() < 0.5)
        if ok.sum() < 50:
            continue
        ua = cv2.undistortPoints(p[ok], K, dist)
        ub = cv2.undistortPoints(q[ok], K, dist)
        E, m = cv2.findEssentialMat(ua, ub, np.eye(3), cv2.RANSAC, 0.999, 1.0 / K[0, 0])
        if E is None or E.shape != (3, 3):
            continue
        _, R, _, _ = cv2.recoverPose(E, ua, ub, np.eye(3), mask=m)
        out.append((ta, tb, R.T))  # x_b = R x_a + t: camera b in camera a is R^T
    return out


def hand_interp(path):
    h = np.loadtxt(path, comments="#")
    ht = h[:, 0]
    Rs = [q2m(q) for q in h[:, 4:8]]

    def at(t):
        k = int(np.searchsorted(ht, t)) - 1
        if k < 0 or k + 1 >= len(ht):
            return None
        u = (t - ht[k]) / (ht[k + 1] - ht[k])
        return Rs[k] @ exp(u * log(Rs[k].T @ Rs[k + 1]))

    return at


def solve(A, B):
    # linear: q_A q_X - q_X q_B = 0
    M = np.vstack([qleft(m2q(a)) - qright(m2q(b)) for a, b in zip(A, B)])
    q = np.linalg.svd(M)[2][-1]
    w, x, y, z = q
    Rx = q2m(np.array([x, y, z, w]))
    for _ in range(30):
        H = np.zeros((3, 3))
        g = np.zeros(3)
        for a, b in zip(A, B):
            r0 = log(b.T @ Rx.T @ a @ Rx)
            J = np.zeros((3, 3))
            for k in range(3):
                d = np.zeros(3)
                d[k] = 1e-6
                J[:, k] = (log(b.T @ (Rx @ exp(d)).T @ a @ (Rx @ exp(d))) - r0) / 1e-6
            wgt = 1.0 / max(np.linalg.norm(r0), np.radians(0.3))
            H += wgt * J.T @ J
            g += wgt * J.T @ r0
        dx = -np.linalg.solve(H, g)
        Rx = Rx @ exp(dx)
        if np.linalg.norm(dx) < 1e-10:
            break
    res = [angle_deg(b.T @ Rx.T @ a @ Rx) for a, b in zip(A, B)]
    return Rx, float(np.median(res))


def main(argv):
    if len(argv) < 3:
        sys.exit(__doc__)
    session, hand = argv[1], argv[2]
    gap = int(argv[argv.index("--gap") + 1]) if "--gap" in argv else 4
    xres = argv[argv.index("--x") + 1] if "--x" in argv else None
    pairs = image_rotations(session, gap, "--centre" in argv)
    at = hand_interp(hand)
    best = None
    for d in np.arange(-0.1, 0.1001, 0.005):
        A, B = [], []
        for ta, tb, Cb in pairs:
            ra, rb = at(ta + d), at(tb + d)
            if ra is None or rb is None:
                continue
            Am = ra.T @ rb
            if angle_deg(Am) < 2:  # too little rotation to carry R_X
                continue
            A.append(Am)
            B.append(Cb)
        if len(A) < 10:
            continue
        Rx, med = solve(A, B)
        if best is None or med < best[1]:
            best = (Rx, med, float(d), len(A), A, B)
    if best is None:
        sys.exit("rotation_second_opinion: fewer than 10 usable pairs")
    Rx, med, d, n, A, B = best
    # delete-a-block jackknife over BLOCKS time blocks of the pairs: the
    # spread of R_X (sqrt of the covariance's trace, deg), errors shared
    # within a block included
    BLOCKS = 10
    dev = []
    for b in range(BLOCKS):
        keep = [i for i in range(len(A)) if i * BLOCKS // len(A) != b]
        Rb, _ = solve([A[i] for i in keep], [B[i] for i in keep])
        dev.append(log(Rx.T @ Rb))
    dev = np.array(dev)
    cov = (BLOCKS - 1) / BLOCKS * (dev - dev.mean(0)).T @ (dev - dev.mean(0))
    out = {"pairs": n, "gap_frames": gap, "time_offset_s": d, "median_residual_deg": med,
           "sigma_jackknife_deg": float(np.degrees(np.sqrt(np.trace(cov)))),
           "R_marker_camera": Rx.tolist()}
    tp = os.path.join(session, "truth.json")
    if os.path.exists(tp):
        Xt = np.array(json.load(open(tp))["T_marker_camera"])[:3, :3]
        e = log(Xt.T @ Rx)
        out["to_truth_deg"] = float(np.degrees(np.linalg.norm(e)))
        out["to_truth_axis_camera"] = (e / max(np.linalg.norm(e), 1e-12)).tolist()
    if xres:
        Xp = np.array(json.load(open(xres))["T_marker_camera"])[:3, :3]
        out["to_product_deg"] = angle_deg(Xp.T @ Rx)
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv)
