#!/usr/bin/python3
"""Real photographs with no target in them: any identification is false.

Downloads the scikit-image 0.26.0 wheel from the Python package registry
(pip download; cached under OUT/.cache), takes the 19 real photographs and
scans among its sample data (people, a cat, coins, coffee, gravel, grass,
brick, a star field, microscopy, a retina, the moon, a rocket, motorcycles,
printed text), checks each file against its pinned SHA-256, and writes
8-bit grey PNGs at the cameras' sizes (384x288, 720x576 and 1024x768)
into OUT/384x288, OUT/720x576 and OUT/1024x768: for each photograph the whole of it scaled
to cover the frame, two crops of it at twice that scale, a tiling at half
scale (many small features), and the negative of each of those four (dark
marks see bright blobs as dark ones): 152 images per size. Deterministic
(seeded crops, pinned sources). The photographs are not committed (their
licences are scikit-image's, per file); the images are rebuilt here.

Needs Pillow and pip (Debian's python3-pil and python3-pip, installed by
scripts/setup; run it with /usr/bin/python3). Exits 0 with "skipped: ..."
on stderr and no output folder when the download is unavailable, so that
scripts/reproduce goes on offline.

Usage: scripts/real_photos.py OUT
"""

import hashlib
import os
import random
import subprocess
import sys
import tempfile
import zipfile

WHEEL = "scikit-image==0.26.0"
PHOTOS = {
    "astronaut.png": "88431cd9653ccd539741b555fb0a46b61558b301d4110412b5bc28b5e3ea6cb5",
    "brick.png": "7966caf324f6ba843118d98f7a07746d22f6a343430add0233eca5f6eaaa8fcf",
    "camera.png": "b0793d2adda0fa6ae899c03989482bff9a42d3d5690fc7e3648f2795d730c23a",
    "cell.png": "8d23a7fb81f7cc877cd09f330357fc7f595651306e84e17252f6e0a1b3f61515",
    "chelsea.png": "596aa1e7cb875eb79f437e310381d26b338a81c2da23439704a73c4651e8c4bb",
    "clock_motion.png": "f029226b28b642e80113d86622e9b215ee067a0966feaf5e60604a1e05733955",
    "coffee.png": "cc02f8ca188b167c775a7101b5d767d1e71792cf762c33d6fa15a4599b5a8de7",
    "coins.png": "f8d773fc9cfa6f4d8e5942dc34d0a0788fcaed2a4fefbbed0aef5398d7ef4cba",
    "grass.png": "b6b6022426b38936c43a4ac09635cd78af074e90f42ffa8227ac8b7452d39f89",
    "gravel.png": "c48615b451bf1e606fbd72c0aa9f8cc0f068ab7111ef7d93bb9b0f2586440c12",
    "hubble_deep_field.jpg": "3a19c5dd8a927a9334bb1229a6d63711b1c0c767fb27e2286e7c84a3e2c2f5f4",
    "ihc.png": "f8dd1aa387ddd1f49d8ad13b50921b237df8e9b262606d258770687b0ef93cef",
    "moon.png": "78739619d11f7eb9c165bb5d2efd4772cee557812ec847532dbb1d92ef71f577",
    "motorcycle_left.png": "db18e9c4157617403c3537a6ba355dfeafe9a7eabb6b9b94cb33f6525dd49179",
    "motorcycle_right.png": "5fc913ae870e42a4b662314bc904d1786bcad8e2f0b9b67dba5a229406357797",
    "retina.jpg": "38a07f36f27f095e818aea7b96d34202c05176d30253c66733f2e00379e9e0e6",
    "rocket.jpg": "c2dd0de7c538df8d111e479619b129464d0269d0ae5fd18ca91d33a7fdfea95c",
    "page.png": "341a6f0a61557662b02734a9b6e56ec33a915b2c41886b97509dedf2a43b47a3",
    "text.png": "bd84aa3a6e3c9887850d45d606c96b2e59433fbef50338570b63c319e668e6d1",
}
SIZES = [(384, 288), (720, 576), (1024, 768)]


def skip(why):
    print(f"skipped: {why}", file=sys.stderr)
    sys.exit(0)


def pillow():
    try:
        from PIL import Image, ImageOps
    except ImportError:
        sys.exit(
            f"error: {sys.executable} has no Pillow: run scripts/setup (it installs Debian's "
            "python3-pil) and run this script with /usr/bin/python3"
        )
    return Image, ImageOps


def wheel(cache):
    os.makedirs(cache, exist_ok=True)
    found = [f for f in os.listdir(cache) if f.startswith("scikit_image-0.26.0") and f.endswith(".whl")]
    if not found:
        # Any platform's wheel holds the same sample data; pin one.
        cmd = [
            sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
            "--python-version", "3.11", "--platform", "manylinux_2_28_x86_64", "-d", cache, WHEEL,
        ]
        result = subprocess.run(cmd, capture_output=True, text=True)
        found = [f for f in os.listdir(cache) if f.startswith("scikit_image-0.26.0") and f.endswith(".whl")]
        if result.returncode != 0 or not found:
            skip(f"could not download {WHEEL}: {result.stderr.strip()[-300:]}")
    return os.path.join(cache, sorted(found)[0])


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    out = sys.argv[1]
    Image, ImageOps = pillow()
    path = wheel(os.path.join(out, ".cache"))
    rng = random.Random(7)
    written = 0
    with zipfile.ZipFile(path) as z, tempfile.TemporaryDirectory() as tmp:
        for name, digest in PHOTOS.items():
            data = z.read(f"skimage/data/{name}")
            got = hashlib.sha256(data).hexdigest()
            if got != digest:
                sys.exit(f"error: {path}: skimage/data/{name} has SHA-256 {got}, expected {digest}")
            src = os.path.join(tmp, name)
            with open(src, "wb") as f:
                f.write(data)
            im = Image.open(src).convert("L")
            base = os.path.splitext(name)[0]
            for w, h in SIZES:
                folder = os.path.join(out, f"{w}x{h}")
                os.makedirs(folder, exist_ok=True)
                s = max(w / im.width, h / im.height)
                cover = im.resize((max(w, round(im.width * s)), max(h, round(im.height * s))), Image.BICUBIC)
                left, top = (cover.width - w) // 2, (cover.height - h) // 2
                variants = [("cover", cover.crop((left, top, left + w, top + h)))]
                zoom = im.resize((round(cover.width * 2), round(cover.height * 2)), Image.BICUBIC)
                for k in range(2):
                    left, top = rng.randint(0, zoom.width - w), rng.randint(0, zoom.height - h)
                    variants.append((f"zoom{k}", zoom.crop((left, top, left + w, top + h))))
                small = im.resize((max(1, im.width // 2), max(1, im.height // 2)), Image.BICUBIC)
                tiled = Image.new("L", (w, h))
                for y in range(0, h, small.height):
                    for x in range(0, w, small.width):
                        tiled.paste(small, (x, y))
                variants.append(("tiled", tiled))
                for tag, v in variants:
                    for negative in (False, True):
                        image = ImageOps.invert(v) if negative else v
                        final = os.path.join(folder, f"{base}_{tag}{'_neg' if negative else ''}.png")
                        part = final + ".part.png"
                        # No colour profile (an RGB one is invalid in a grey PNG).
                        image.save(part, format="PNG", icc_profile=None)
                        os.replace(part, final)
                        written += 1
    print(f"wrote {written} real-photograph images (no target) to {out}/{{384x288,720x576,1024x768}}")


if __name__ == "__main__":
    main()
