"""CPU time of the SIFT extraction that SfM and ego localization run, per image, at the sample
clips' sizes and at the release's (exo 3840x2160, Aria RGB 1408x1408), one thread, the project's
SIFT settings (CameraPosesSettings: max 8192 features, first octave -1, max image size 3200).

    .venv/bin/python benchmarks/sift_sizes.py [--repeat 2]

The full-size images are sample frames of data_samples/tagging_s01 upscaled (bicubic): the cost of
the image pyramid at that pixel count, with fewer features than a real full-size frame would give
(so SIFT's descriptor part, and matching, are underestimated at full size).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import pycolmap

from eh_core.calibration.settings import CameraPosesSettings
from eh_core.native_log import capture_native_log

ROOT = Path(__file__).resolve().parents[1]
CASES = (("exo", "exo/cam01/images/00001.jpg", (576, 324)), ("exo", "exo/cam01/images/00001.jpg", (3840, 2160)),
         ("ego rgb", "ego/aria01/images/rgb/00001.jpg", (256, 256)),
         ("ego rgb", "ego/aria01/images/rgb/00001.jpg", (1408, 1408)))


def extract(image, repeat: int) -> tuple[float, int]:
    s = CameraPosesSettings()
    options = pycolmap.FeatureExtractionOptions()
    options.num_threads = 1
    options.max_image_size = s.sfm_max_image_size
    options.sift.max_num_features = s.sfm_max_num_features
    options.sift.first_octave = s.sfm_first_octave
    options.sift.peak_threshold = s.sfm_peak_threshold
    best, count = float("inf"), 0
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp:
            cv2.imwrite(str(Path(tmp) / "a.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, 95])
            db = Path(tmp) / "db.db"
            t0 = time.process_time()
            with capture_native_log():
                pycolmap.extract_features(db, tmp, image_names=["a.jpg"], extraction_options=options,
                                          device=pycolmap.Device.cpu)
            best = min(best, time.process_time() - t0)
            database = pycolmap.Database.open(str(db))
            count = int(database.num_keypoints())
            database.close()
    return best, count


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip", type=Path, default=ROOT / "data_samples" / "tagging_s01")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    print("| image | size | CPU s per image (best of repeats) | keypoints |\n|---|---|---:|---:|")
    for label, rel, (w, h) in CASES:
        image = cv2.resize(cv2.imread(str(args.clip / rel)), (w, h), interpolation=cv2.INTER_CUBIC)
        sec, n = extract(image, args.repeat)
        print(f"| {label} | {w}x{h} | {sec:.2f} | {n} |", flush=True)


if __name__ == "__main__":
    main()
