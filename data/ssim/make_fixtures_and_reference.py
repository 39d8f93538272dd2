#!/usr/bin/env python3
"""Makes the SSIM fixtures of this folder and prints scikit-image's reference values.

Run from this folder with a venv holding scikit-image 0.26.0 (numpy 2.4.6, scipy
1.17.1) and Pillow 13.0.0:
    python3 -m venv /tmp/venv-sk && /tmp/venv-sk/bin/pip install scikit-image pillow
    /tmp/venv-sk/bin/python make_fixtures_and_reference.py /work/shared/data
The values it prints are pasted into engine/src/orientation/ssim.rs
(test `agrees_with_scikit_image_on_real_photos`).
"""
import os
import sys

import numpy as np
from PIL import Image
from scipy import ndimage
from skimage.color import rgb2gray
from skimage.metrics import structural_similarity

SRC = "iss/eol_small_night_sprites_lightning"
A, B = "ISS066-E-24523", "ISS066-E-24524"
KW = dict(gaussian_weights=True, sigma=1.5, use_sample_covariance=False)


def main():
    shared = sys.argv[1] if len(sys.argv) > 1 else "../../../shared/data"
    if not os.path.exists(f"{A}.png"):
        # Lossless copies of the JPEGs as decoded by Pillow (libjpeg-turbo): JPEG
        # decoders differ by a grey level here and there, PNG does not.
        for n in (A, B):
            Image.open(f"{shared}/{SRC}/{n}.JPG").convert("RGB").save(f"{n}.png", optimize=True)
    a = rgb2gray(np.asarray(Image.open(f"{A}.png")))
    b = rgb2gray(np.asarray(Image.open(f"{B}.png")))
    if not os.path.exists(f"{A}_degraded.png"):
        # Blur, gamma and noise, then 8-bit grey (deterministic: fixed seed).
        rng = np.random.default_rng(2024)
        d = ndimage.gaussian_filter(a, 1.2) ** 0.7 + rng.normal(0.0, 0.01, a.shape)
        d = np.round(np.clip(d, 0.0, 1.0) * 255.0).astype(np.uint8)
        Image.fromarray(d, mode="L").save(f"{A}_degraded.png", optimize=True)
    d = np.asarray(Image.open(f"{A}_degraded.png")).astype(np.float64) / 255.0
    print("a vs b, data_range=1.0:", repr(structural_similarity(a, b, data_range=1.0, **KW)))
    print("a vs degraded, data_range=1.0:", repr(structural_similarity(a, d, data_range=1.0, **KW)))
    print("b vs degraded, data_range=0.5:", repr(structural_similarity(b, d, data_range=0.5, **KW)))
    _, s = structural_similarity(a, d, data_range=1.0, full=True, **KW)
    h, w = s.shape
    for (r, c) in ((0, 0), (h - 1, w - 1), (2, 637), (200, 300)):
        print(f"map a vs degraded [row {r}, col {c}]:", repr(float(s[r, c])))


if __name__ == "__main__":
    main()
