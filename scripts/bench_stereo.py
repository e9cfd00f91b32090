#!/usr/bin/env python3
"""Dense-stereo benchmark: `ground stereo` against OpenCV StereoSGBM in the same run.

Speed: both matchers on the same 1024 x 1024 pair with 64 and 128 disparities; the figure is
Mpix * disparities / s from the median of several runs (matcher time only: no file I/O on either
side), wall-clock. OpenCV's CPU time (process time) is printed beside its wall time: StereoSGBM in
MODE_SGBM runs on one thread, `ground stereo` on all of them (rayon), so on a shared machine the
wall-clock ratio depends on how many cores are free; the load average is printed too. The pair is Middlebury Cones (quarter size) resized to 1024 x 1024 with bicubic
interpolation (disparities become up to ~125 px), until the simulator commits a rendered pair.

Accuracy: bad-2.0 on Middlebury Cones, non-occluded pixels with known truth, columns x >= 64,
missing disparities counted as bad (the protocol of shared/data/README.md).

OpenCV parameters are the README's: mode SGBM, block 5, P1 200, P2 800, uniqueness 10, speckle
window 100, speckle range 2.

Usage: python3 scripts/bench_stereo.py [--runs 7] [--ground target/release/ground]
(build first: cargo build --release -p ground). Installs opencv-python-headless and tifffile with
pip when they are missing.
"""

import argparse
import importlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONES = os.path.join(ROOT, "ground", "tests", "fixtures", "middlebury_cones")


def ensure(module, package):
    try:
        return importlib.import_module(module)
    except ImportError:
        subprocess.check_call([sys.executable, "-m", "pip", "install", "-q", package])
        return importlib.import_module(module)


cv2 = ensure("cv2", "opencv-python-headless")
np = ensure("numpy", "numpy")
tifffile = ensure("tifffile", "tifffile")


def opencv_sgbm(num_disp):
    return cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num_disp,
        blockSize=5,
        P1=200,
        P2=800,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )


def opencv_disparity(left, right, num_disp):
    d = opencv_sgbm(num_disp).compute(left, right).astype(np.float32) / 16.0
    d[d < 0] = np.nan
    return d


def bad2(disp, truth, visible, first_col=64):
    mask = (truth > 0) & (visible > 0)
    mask[:, :first_col] = False
    ok = np.abs(disp - truth) <= 2.0  # NaN compares False: missing counts as bad
    return 100.0 * np.count_nonzero(mask & ~ok) / np.count_nonzero(mask)


def run_ground(exe, left, right, num_disp, out, runs, matcher="sgm"):
    cmd = [exe, "stereo", left, right, "--min-disp", "0", "--max-disp", str(num_disp - 1),
           "--matcher", matcher, "--out", out, "--repeat", str(runs)]
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    report = json.loads(res.stdout.strip().splitlines()[-1])
    return report["match_ms"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--ground", default=os.path.join(ROOT, "target", "release", "ground"))
    args = ap.parse_args()

    left = tifffile.imread(os.path.join(CONES, "left.tif"))
    right = tifffile.imread(os.path.join(CONES, "right.tif"))
    truth = tifffile.imread(os.path.join(CONES, "disp_left.tif"))
    visible = cv2.imread(os.path.join(CONES, "occlusion.png"), cv2.IMREAD_GRAYSCALE)

    with tempfile.TemporaryDirectory() as tmp:
        # Accuracy on Cones.
        out = os.path.join(tmp, "cones.tif")
        acc = {"OpenCV StereoSGBM": bad2(opencv_disparity(left, right, 64), truth, visible)}
        for matcher in ("sgm", "ncc-dp"):
            run_ground(args.ground, os.path.join(CONES, "left.tif"), os.path.join(CONES, "right.tif"),
                       64, out, 1, matcher)
            acc[f"ground stereo --matcher {matcher}"] = bad2(tifffile.imread(out), truth, visible)

        # Speed on a 1024 x 1024 pair.
        size = (1024, 1024)
        big_l = cv2.resize(left, size, interpolation=cv2.INTER_CUBIC)
        big_r = cv2.resize(right, size, interpolation=cv2.INTER_CUBIC)
        lp, rp = os.path.join(tmp, "l.png"), os.path.join(tmp, "r.png")
        cv2.imwrite(lp, big_l)
        cv2.imwrite(rp, big_r)
        mpix = size[0] * size[1] / 1e6
        rows = []
        for nd in (64, 128):
            matcher = opencv_sgbm(nd)
            matcher.compute(big_l, big_r)  # warm-up
            cv_ms, cv_cpu_ms = [], []
            for _ in range(args.runs):
                t, c = time.perf_counter(), time.process_time()
                matcher.compute(big_l, big_r)
                cv_ms.append((time.perf_counter() - t) * 1e3)
                cv_cpu_ms.append((time.process_time() - c) * 1e3)
            ours_ms = run_ground(args.ground, lp, rp, nd, os.path.join(tmp, "big.tif"), args.runs)
            cv_med, ours_med = statistics.median(cv_ms), statistics.median(ours_ms)
            rows.append((nd, cv_med, statistics.median(cv_cpu_ms), mpix * nd / (cv_med / 1e3),
                         ours_med, mpix * nd / (ours_med / 1e3)))

    print(f"CPU threads visible: {os.cpu_count()}, OpenCV threads: {cv2.getNumThreads()}, "
          f"load average at the end: {os.getloadavg()[0]:.2f}")
    print("\nAccuracy, Middlebury Cones (bad-2.0 %, non-occluded, x >= 64, missing = bad):\n")
    print("| matcher | bad-2.0 % |\n|---|---|")
    for name, value in acc.items():
        print(f"| {name} | {value:.2f} |")
    print(f"\nSpeed, 1024 x 1024 (Cones resized), median of {args.runs} runs:\n")
    print("| disparities | OpenCV ms | OpenCV CPU ms | OpenCV Mpix·disp/s | ground ms | ground Mpix·disp/s | ratio ground/OpenCV |")
    print("|---|---|---|---|---|---|---|")
    for nd, cv_med, cv_cpu, cv_rate, ours_med, ours_rate in rows:
        print(f"| {nd} | {cv_med:.1f} | {cv_cpu:.1f} | {cv_rate:.0f} | {ours_med:.1f} | {ours_rate:.0f} | {ours_rate / cv_rate:.2f} |")


if __name__ == "__main__":
    main()
