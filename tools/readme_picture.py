"""Composes docs/econ_ex_seed0.png from an ECON_EX output directory: the input image, the
result's 4-view normal strip above the ground truth's.

    cargo run --release -- run graphs/econ_ex.ron && python3 tools/readme_picture.py out/econ_ex

Needs: pip install pillow
"""

import sys

from PIL import Image


def main() -> None:
    out_dir = sys.argv[1] if len(sys.argv) > 1 else "out/econ_ex"
    target = sys.argv[2] if len(sys.argv) > 2 else "docs/econ_ex_seed0.png"
    rgb = Image.open(f"{out_dir}/rgb.png").convert("RGB")
    strip = Image.open(f"{out_dir}/normals.png").convert("RGB")
    strip_gt = Image.open(f"{out_dir}/normals_gt.png").convert("RGB")
    picture = Image.new("RGB", (1280, 512), (255, 255, 255))
    picture.paste(rgb.resize((256, 256)), (0, 0))
    picture.paste(strip.resize((1024, 256)), (256, 0))
    picture.paste(strip_gt.resize((1024, 256)), (256, 256))
    picture.save(target, optimize=True)


if __name__ == "__main__":
    main()
