#!/usr/bin/env python3
"""Prepares one static scene for both engines.

prepare.py SCENE COUNT OUT: SCENE is a `synth --format nerfstudio --frames 1
--pinhole` export; OUT/ours is the scene with its point cloud cut to COUNT
points (every engine starts from the same points), OUT/peer the same views
as a peer reads nerfstudio data: transforms.json with the training frames
and transforms_test.json with the held-out ones (it does not read
test_filenames), no masks.
"""
import json
import os
import random
import struct
import sys

scene, count, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]


def cut_cloud(src, dst, count):
    """The binary PLY of x y z (float) red green blue (uchar), COUNT points."""
    data = open(src, "rb").read()
    header, body = data.split(b"end_header\n", 1)
    stride = 15
    points = [body[i:i + stride] for i in range(0, len(body) - stride + 1, stride)]
    if len(points) < count:
        sys.exit(f"{src}: {len(points)} points, fewer than {count}: raise --gt-points")
    random.Random(0).shuffle(points)
    header = header.decode().splitlines()
    header = [f"element vertex {count}" if l.startswith("element vertex") else l for l in header]
    with open(dst, "wb") as f:
        f.write(("\n".join(header) + "\nend_header\n").encode())
        f.write(b"".join(points[:count]))


def link(name, into):
    src = os.path.abspath(os.path.join(scene, name))
    os.symlink(src, os.path.join(into, name))


transforms = json.load(open(os.path.join(scene, "transforms.json")))
test = set(transforms["test_filenames"])
for engine in ("ours", "peer"):
    os.makedirs(os.path.join(out, engine), exist_ok=True)
    cut_cloud(os.path.join(scene, "sparse_pc.ply"), os.path.join(out, engine, "sparse_pc.ply"), count)
    link("images", os.path.join(out, engine))
link("masks", os.path.join(out, "ours"))
json.dump(transforms, open(os.path.join(out, "ours", "transforms.json"), "w"), indent=1)
peer = {k: v for k, v in transforms.items() if k not in ("frames", "train_filenames", "test_filenames")}
for name, keep in (("transforms.json", False), ("transforms_test.json", True)):
    frames = [
        {k: v for k, v in f.items() if k != "mask_path"}
        for f in transforms["frames"]
        if (f["file_path"] in test) == keep
    ]
    json.dump(dict(peer, frames=frames), open(os.path.join(out, "peer", name), "w"), indent=1)
