#!/usr/bin/env python3
"""Corner-stage speed peer for the calibration (issue 5): our Harris detector against OpenCV's on
the same 1024 x 1024 images in the same run.

Ours (from `cargo bench -p vision --bench calib -- --harris RUNS IMAGE...`, median of RUNS):
  response  the Harris response image alone (gradients, Gaussian-integrated structure tensor,
            det - k trace^2),
  detect    response + 3x3 maxima + grid spread + sub-pixel refinement (what calibration uses),
  features  detect + the NCC patch descriptors.
OpenCV (same images as float32 in 0..1, median of RUNS, cv2.getNumThreads() threads):
  cornerHarris               blockSize 5, Sobel 3, k 0.04 (the response alone),
  goodFeaturesToTrack        useHarrisDetector, blockSize 5, k 0.04, quality 1e-4, minDistance 3,
                             as many corners as ours (response + selection),
  + cornerSubPix             window 9 x 9, 4 iterations, on those corners.
Our Gaussian has sigma 1.2 px (9 taps), OpenCV's block is a 5 x 5 box: the same scale of
integration, not the same filter.

Usage: python3 scripts/bench_calib_peer.py [--runs 11] [--root WORKSPACE] [IMAGE ...]
Default images: the left image of the calibration preset's first pair (rendered by
`cargo bench -p vision --bench calib` into the temp dir) when present, and the real MSL Navcam
left image. Uses the system's cv2 when importable, else installs opencv-python-headless into a venv
under ~/.cache/robust-bench-calib.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAVCAM = os.path.join(ROOT, "ground", "tests", "fixtures", "msl_navcam",
                      "NLB_524534514EDR_F0562034NCAM00280M_.jpeg")
PRESET = os.path.join(tempfile.gettempdir(), "ground-calib-bench-1024", "calibration",
                      "pair_000_left.png")


# The peer's exact versions, so that its timings are reproducible (the figures in BENCHMARKS.md
# were taken with these).
PEER_PACKAGES = ["opencv-python-headless==5.1.0.95", "numpy==2.4.6"]


def ensure_opencv():
    """Imports cv2 and numpy, re-running this script in a cached venv when they are missing."""
    try:
        import cv2  # noqa: F401
        import numpy  # noqa: F401
        return
    except ImportError:
        pass
    cache = os.environ.get("XDG_CACHE_HOME", os.path.join(os.path.expanduser("~"), ".cache"))
    venv = os.path.join(cache, "robust-bench-calib", "venv")
    python = os.path.join(venv, "bin", "python")
    if os.path.realpath(sys.executable) == os.path.realpath(python):
        sys.exit("opencv-python-headless is not importable even in " + venv)
    if not os.path.exists(python):
        subprocess.check_call([sys.executable, "-m", "venv", venv])
    subprocess.check_call([python, "-m", "pip", "install", "-q", *PEER_PACKAGES])
    os.execv(python, [python] + sys.argv)


def median_ms(fn, runs):
    times = []
    result = None
    for _ in range(runs):
        t = time.perf_counter()
        result = fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times), result


def opencv_times(path, corners, runs):
    import cv2
    import numpy as np

    raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if raw is None:
        sys.exit(f"OpenCV cannot read {path}")
    if raw.ndim == 3:
        raw = cv2.cvtColor(raw, cv2.COLOR_BGR2GRAY)
    img = (raw.astype(np.float32) / float(np.iinfo(raw.dtype).max)).astype(np.float32)
    harris_ms, _ = median_ms(lambda: cv2.cornerHarris(img, 5, 3, 0.04), runs)
    gftt = lambda: cv2.goodFeaturesToTrack(img, maxCorners=corners, qualityLevel=1e-4,
                                           minDistance=3, blockSize=5, useHarrisDetector=True,
                                           k=0.04)
    gftt_ms, found = median_ms(gftt, runs)
    found = found if found is not None else np.zeros((0, 1, 2), np.float32)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 4, 1e-3)
    subpix_ms, _ = median_ms(
        lambda: cv2.cornerSubPix(img, found.copy(), (4, 4), (-1, -1), criteria), runs)
    return {
        "cornerHarris_ms": harris_ms,
        "gftt_ms": gftt_ms,
        "gftt_subpix_ms": gftt_ms + subpix_ms,
        "opencv_corners": int(found.shape[0]),
        "opencv_threads": cv2.getNumThreads(),
        "opencv_version": cv2.__version__,
    }


def ours(images, runs, root):
    cmd = ["cargo", "bench", "-q", "-p", "ground", "--bench", "calib", "--", "--harris",
           str(runs)] + [os.path.abspath(p) for p in images]
    res = subprocess.run(cmd, cwd=root, check=True, capture_output=True, text=True)
    return [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=11)
    ap.add_argument("--root", default=ROOT, help="workspace to build ours in (default: this one)")
    ap.add_argument("images", nargs="*")
    args = ap.parse_args()
    ensure_opencv()
    images = args.images or [p for p in (PRESET, NAVCAM) if os.path.exists(p)]
    if not images:
        sys.exit("no images: pass some, or render the preset with cargo bench -p vision --bench calib")
    print("| image | ours response ms | OpenCV cornerHarris ms | ratio | ours detect ms "
          "(corners) | OpenCV goodFeaturesToTrack + cornerSubPix ms (corners) | ratio |")
    print("|---|---|---|---|---|---|---|")
    for record in ours(images, args.runs, args.root):
        cv = opencv_times(record["image"], record["corners"], args.runs)
        name = os.path.basename(record["image"])
        print(f"| {name} | {record['response_ms']:.1f} | {cv['cornerHarris_ms']:.1f} | "
              f"{record['response_ms'] / cv['cornerHarris_ms']:.2f} | "
              f"{record['detect_ms']:.1f} ({record['corners']}) | "
              f"{cv['gftt_subpix_ms']:.1f} ({cv['opencv_corners']}) | "
              f"{record['detect_ms'] / cv['gftt_subpix_ms']:.2f} |")
        print(f"  ours: {record['threads']} threads, features (detect + descriptors) "
              f"{record['features_ms']:.1f} ms; OpenCV {cv['opencv_version']}, "
              f"{cv['opencv_threads']} threads, goodFeaturesToTrack alone {cv['gftt_ms']:.1f} ms",
              flush=True)


if __name__ == "__main__":
    main()
