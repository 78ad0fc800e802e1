"""Render the template face with a checker and the canonical landmarks on its SEMM UV, to eyeball the warp.

    .venv/bin/python scripts/preview/preview_template.py [--out out/template_preview.png] [--samples 16]

Writes one PNG: the texture in the canonical frame (iBUG landmarks in red, the template's landmark targets
circled), a front and a three-quarter Cycles render of it (CPU, 256 x 256), and a front render with a
procedural old face's detail map (shaded relief) instead, so forehead lines, crow's feet and nasolabial folds
show where they land. Outside the frame the texture is black, so the crop's extent shows on the head.
Needs the assets (`.venv/bin/python scripts/build/fetch_assets.py`).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SIZE = 256


def texture(size: int = 512) -> np.ndarray:
    """RGB uint8 in the canonical frame (row 0 = forehead): checker of 16 px cells, 32 px grid, landmarks."""
    import cv2

    from semm_model.face.canonical_frame import LANDMARK_TARGETS, canonical_uv
    from semm_model.landmarks import LANDMARKS_UV

    s = size / 256
    r, c = np.mgrid[0:size, 0:size] // int(16 * s)
    img = np.where(((r + c) % 2 == 0)[..., None], [235, 225, 200], [170, 190, 215]).astype(np.uint8)
    img[::int(32 * s)] = img[:, ::int(32 * s)] = (90, 90, 90)
    for u, v in LANDMARKS_UV[np.isfinite(LANDMARKS_UV[:, 0])]:
        cv2.circle(img, (int(u * size), int((1 - v) * size)), max(2, int(1.5 * s)), (220, 30, 30), -1, cv2.LINE_AA)
    for name in LANDMARK_TARGETS:
        u, v = canonical_uv(name)
        cv2.circle(img, (int(u * size), int((1 - v) * size)), int(3.5 * s), (20, 120, 20), 1, cv2.LINE_AA)
    return img


def wrinkles(size: int = 512, age: float = 75.0, seed: int = 3) -> np.ndarray:
    """RGB uint8: a procedural identity's detail map (neutral, old) as shaded relief, in the canonical frame."""
    import cv2

    from semm_model.teacher.procedural import render as render_map
    from semm_model.teacher.sampling import sample_identity
    from semm_model.io.preview import shade

    displacement, _ = render_map(sample_identity(np.random.default_rng(seed)), np.zeros(51, np.float32), age)
    relief = cv2.resize(shade(displacement, relief=20.0), (size, size), interpolation=cv2.INTER_CUBIC)
    return np.repeat(relief[..., None], 3, axis=2)


def render(out_dir: Path, samples: int) -> list[np.ndarray]:
    """Renders of the template face textured through its SEMM UV layer: the checker and landmarks from the
    front and at three-quarters, then procedural wrinkles from the front."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="semm_preview_"))
    import bpy
    import cv2

    import semm_blender
    from semm_blender.demo import use_cycles_cpu

    semm_blender.register()
    try:
        bpy.ops.wm.read_homefile(use_empty=True)
        bpy.ops.semm.add_template_face()
        ob = bpy.context.active_object
        tex_path = out_dir / "_template_preview_texture.png"
        wrinkle_path = out_dir / "_template_preview_wrinkle_map.png"
        cv2.imwrite(str(tex_path), texture()[..., ::-1])
        cv2.imwrite(str(wrinkle_path), wrinkles())
        mat = bpy.data.materials.new("SEMM preview")
        nt = mat.node_tree
        bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
        uv = nt.nodes.new("ShaderNodeUVMap")
        uv.uv_map = "SEMM"
        img = nt.nodes.new("ShaderNodeTexImage")
        img.image = bpy.data.images.load(str(tex_path))
        img.extension = "CLIP"  # black outside the canonical frame
        nt.links.new(uv.outputs["UV"], img.inputs["Vector"])
        nt.links.new(img.outputs["Color"], bsdf.inputs["Base Color"])
        bsdf.inputs["Roughness"].default_value = 0.6
        ob.data.materials.append(mat)

        scene = bpy.context.scene
        use_cycles_cpu(scene, SIZE, samples)
        scene.world = scene.world or bpy.data.worlds.new("World")
        scene.world.color = (0.25, 0.25, 0.25)
        sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
        sun.data.energy = 3.0
        sun.rotation_euler = (math.radians(60), 0.0, math.radians(-25))
        scene.collection.objects.link(sun)
        cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        cam.data.type = "ORTHO"
        cam.data.ortho_scale = 0.23
        scene.collection.objects.link(cam)
        scene.camera = cam
        centre = np.array(ob.location) + [0.0, 0.0, 0.012]  # the face, a little above the head's centre
        shots = []
        for name, angle in (("front", 0.0), ("three_quarter", 35.0), ("wrinkles", 0.0)):
            if name == "wrinkles":
                img.image = bpy.data.images.load(str(wrinkle_path))
            a = math.radians(angle)
            cam.location = tuple(centre + 1.0 * np.array([math.sin(a), -math.cos(a), 0.0]))
            cam.rotation_euler = (math.radians(90), 0.0, a)
            path = out_dir / f"_template_preview_{name}.png"
            scene.render.filepath = str(path)
            bpy.ops.render.render(write_still=True)
            shots.append(cv2.imread(str(path))[..., ::-1])
            path.unlink()
        tex_path.unlink()
        wrinkle_path.unlink()
        return shots
    finally:
        semm_blender.unregister()


def main(argv: list[str] | None = None) -> int:
    import cv2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "template_preview.png")
    ap.add_argument("--samples", type=int, default=16)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from semm_model.face.template_face import TemplateAssetsMissing, require_assets

    try:
        require_assets()
    except TemplateAssetsMissing as exc:
        raise SystemExit(f"preview_template: {exc}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tiles = [cv2.resize(texture(), (SIZE, SIZE), interpolation=cv2.INTER_AREA), *render(args.out.parent, args.samples)]
    labels = ("SEMM frame (canonical)", "front", "three-quarter", "procedural wrinkles, age 75")
    pad, cap = 4, 18
    sheet = np.full((SIZE + cap + 2 * pad, len(tiles) * (SIZE + pad) + pad, 3), 255, np.uint8)
    for i, (tile, label) in enumerate(zip(tiles, labels)):
        x = pad + i * (SIZE + pad)
        sheet[pad:pad + SIZE, x:x + SIZE] = tile
        cv2.putText(sheet, label, (x + 2, pad + SIZE + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(args.out), sheet[..., ::-1])
    print(f"preview_template: wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
