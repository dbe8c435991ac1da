"""Generates the small ONNX test models of nodes/learned/tests/fixtures and their expected
outputs, computed with Python onnxruntime and an independent numpy/PIL/OpenCV implementation of
ECON's pre/post-processing (econ-reference §2.5, §4.1, §4.4).

Usage (repository root): python3 tools/onnx/make_fixtures.py
Needs: pip install numpy onnx onnxruntime==1.24.4 pillow opencv-python-headless

Inputs are derived from ../shared/data/dbini_synthetic (real project data) the same way the
Rust tests derive them: every 4th pixel starting at (2, 2) for the 128² normal-net case, the
full 512² for segmentation.
"""

import json
import os
import sys

import cv2
import numpy as np
import onnxruntime as ort
from PIL import Image

sys.path.insert(0, os.path.dirname(__file__))
import archs  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DATA = os.path.join(ROOT, "..", "shared", "data", "dbini_synthetic")
OUT = os.path.join(ROOT, "nodes", "learned", "tests", "fixtures")
SUB = 4  # subsampling step of the 128² case
SUB_OFFSET = 2


def read_normals_png(path):
    """16-bit RGB PNG → float64 [H,W,3] normals, n = v/65535·2 − 1."""
    bgr = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    return bgr[:, :, ::-1].astype(np.float64) / 65535.0 * 2.0 - 1.0


def read_mask_png(path):
    return cv2.imread(path, cv2.IMREAD_UNCHANGED) > 127


def normal_colour_u8(normals, mask):
    """The test photo: the normal colour (n+1)/2 quantised to u8 inside the mask, black outside."""
    rgb = np.floor((normals + 1.0) * 0.5 * 255.0 + 0.5)
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    rgb[~mask] = 0
    return rgb


def run(model_path, feeds):
    sess = ort.InferenceSession(model_path, providers=["CPUExecutionProvider"])
    return sess.run(None, feeds)


def econ_normal_case(rng):
    sl = (slice(SUB_OFFSET, None, SUB), slice(SUB_OFFSET, None, SUB))
    mask = read_mask_png(os.path.join(DATA, "mask.png"))[sl]
    clothed_front = read_normals_png(os.path.join(DATA, "normal_front.png"))[sl]
    body_front = read_normals_png(os.path.join(DATA, "noisy", "normal_front.png"))[sl]
    body_back = read_normals_png(os.path.join(DATA, "noisy", "normal_back.png"))[sl]
    image_u8 = normal_colour_u8(clothed_front, mask)
    h, w = mask.shape

    # §2.6 img_icon: (rgb/255 − 0.5)/0.5, masked ⇒ background exactly 0.
    image = image_u8.astype(np.float32) / 255.0
    image_icon = ((image - 0.5) / 0.5) * mask[:, :, None].astype(np.float32)
    # §2.7 rendered body normals: world normals inside, grey (128/255 → 0.00392) outside.
    background = np.float32(128.0 / 255.0 - 0.5) * np.float32(2.0)
    results = {}
    for side, body in (("front", body_front), ("back", body_back)):
        t_normal = np.where(mask[:, :, None], body.astype(np.float32), background).astype(np.float32)
        x = np.concatenate([image_icon, t_normal], axis=2).transpose(2, 0, 1)[None].astype(np.float32)
        weights = archs.random_pix2pixhd_weights(rng, ngf=2, n_down=4, n_blocks=3)
        model = archs.pix2pixhd_generator(weights, h, w, ngf=2, n_down=4, n_blocks=3,
                                          name=f"tiny_econ_normal_{side}")
        path = os.path.join(OUT, f"tiny_normal_{side}.onnx")
        archs.onnx.save(model, path)
        (raw,) = run(path, {"input": x})
        n = raw[0].transpose(1, 2, 0)
        n = n / np.linalg.norm(n, axis=2, keepdims=True)
        inside = np.abs(image_icon).sum(axis=2) != 0
        n = n * inside[:, :, None]
        results[side] = n.astype(np.float32)
        np.save(os.path.join(OUT, f"expected_normal_{side}.npy"), results[side])
    return image_u8, mask


def pil_lanczos(arr_u8, size_wh):
    mode = "RGB" if arr_u8.ndim == 3 else "L"
    return np.asarray(Image.fromarray(arr_u8, mode).resize(size_wh, Image.LANCZOS))


def segment_case(rng):
    mask = read_mask_png(os.path.join(DATA, "mask.png"))
    normals = read_normals_png(os.path.join(DATA, "normal_front.png"))
    image_u8 = normal_colour_u8(normals, mask)
    h, w = mask.shape
    model = archs.tiny_segmenter(rng)
    path = os.path.join(OUT, "tiny_u2net.onnx")
    archs.onnx.save(model, path)
    # rembg's u2net session: LANCZOS to 320², / max, ImageNet mean/std.
    small = pil_lanczos(image_u8, (320, 320)).astype(np.float64)
    small = small / np.max(small)
    mean = np.array([0.485, 0.456, 0.406])
    std = np.array([0.229, 0.224, 0.225])
    x = ((small - mean) / std).transpose(2, 0, 1)[None].astype(np.float32)
    outs = run(path, {"input.1": x})
    pred = outs[0][:, 0, :, :]
    pred = (pred - pred.min()) / (pred.max() - pred.min())
    mask_small = (np.squeeze(pred) * 255).astype(np.uint8)
    soft = pil_lanczos(mask_small, (w, h))
    # post_process_mask: opening (3×3 ellipse) → Gaussian 5×5 σ=2 → threshold at 127.
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    post = cv2.morphologyEx(soft, cv2.MORPH_OPEN, kernel)
    post = cv2.GaussianBlur(post, (5, 5), sigmaX=2, sigmaY=2, borderType=cv2.BORDER_DEFAULT)
    post = np.where(post < 127, 0, 255).astype(np.uint8)
    # remove_floats: fill the largest contour, clear its direct children (holes).
    contours, hierarchy = cv2.findContours(post, cv2.RETR_TREE, cv2.CHAIN_APPROX_NONE)
    final = np.zeros_like(post)
    if contours:
        areas = [cv2.contourArea(c) for c in contours]
        largest = int(np.argmax(areas))
        cv2.drawContours(final, contours, largest, 1, -1)
        for i, hnode in enumerate(hierarchy[0]):
            if hnode[3] == largest:
                cv2.drawContours(final, contours, i, 0, -1)
    Image.fromarray(image_u8).save(os.path.join(OUT, "segment_input.png"))
    Image.fromarray(soft).save(os.path.join(OUT, "expected_segment_soft.png"))
    Image.fromarray((final * 255).astype(np.uint8)).save(os.path.join(OUT, "expected_segment_mask.png"))
    np.save(os.path.join(OUT, "expected_segment_pred320.npy"), outs[0][0, 0].astype(np.float32))


def torch_bilinear_resize(chw, out_h, out_w):
    """F.interpolate(mode="bilinear", align_corners=False) for one [C,H,W] array."""
    c, h, w = chw.shape

    def coords(n_out, n_in):
        src = (np.arange(n_out, dtype=np.float64) + 0.5) * (n_in / n_out) - 0.5
        src = np.maximum(src, 0.0)
        i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, src - i0

    y0, y1, fy = coords(out_h, h)
    x0, x1, fx = coords(out_w, w)
    top = chw[:, y0][:, :, x0] * (1 - fx) + chw[:, y0][:, :, x1] * fx
    bot = chw[:, y1][:, :, x0] * (1 - fx) + chw[:, y1][:, :, x1] * fx
    return top * (1 - fy[:, None]) + bot * fy[:, None]


def single_normal_case(rng, image_u8, mask):
    h, w = mask.shape
    model_h, model_w = 64, 48
    model = archs.tiny_front_normal_model(rng, model_h, model_w)
    path = os.path.join(OUT, "tiny_front_normal.onnx")
    archs.onnx.save(model, path)
    # §4.4: PIL bilinear resize to (h, w) of the model, ToTensor, Normalize(Sapiens mean/std).
    small = np.asarray(Image.fromarray(image_u8).resize((model_w, model_h), Image.BILINEAR)).astype(np.float32) / 255.0
    mean = np.array([123.5, 116.5, 103.5], dtype=np.float32) / 255.0
    std = np.array([58.5, 57.0, 57.5], dtype=np.float32) / 255.0
    x = ((small - mean) / std).transpose(2, 0, 1)[None].astype(np.float32)
    (raw,) = run(path, {"input": x})
    up = torch_bilinear_resize(raw[0].astype(np.float64), h, w)
    up = up / (np.linalg.norm(up, axis=0, keepdims=True) + 1e-5)
    n = up.transpose(1, 2, 0) * mask[:, :, None]
    np.save(os.path.join(OUT, "expected_single_normal.npy"), n.astype(np.float32))


def main():
    os.makedirs(OUT, exist_ok=True)
    rng = np.random.default_rng(20231)
    image_u8, mask = econ_normal_case(rng)
    segment_case(rng)
    single_normal_case(rng, image_u8, mask)
    sizes = {f: os.path.getsize(os.path.join(OUT, f)) for f in sorted(os.listdir(OUT))}
    print(json.dumps(sizes, indent=1), "total", sum(sizes.values()))


if __name__ == "__main__":
    main()
