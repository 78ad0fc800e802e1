"""Command line: `python -m semm_blender bake FILE.blend --start S --end E --out DIR [...]`,
`python -m semm_blender export-engine FILE.blend --out DIR [--components K | --exact] [--object NAME]` and
`python -m semm_blender demo --out DIR`; inside a Blender binary the same through
`blender -b FILE.blend -c semm bake --start S --end E --out DIR [...]`.

Exit code 0 on success; on failure 1 with a one-line reason on stderr (no traceback).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import bpy

from semm_model.face_basis import N_INPUTS
from semm_model.input_checks import FRAME_LIMIT, argument

from . import blender_data
from .bake import bake_rig
from .blender_data import RigError
from .capture import MAX_GAIN, import_capture

FORMAT_NAMES = {"exr": "OPEN_EXR", "png16": "PNG16"}
FRAME = argument("frame", -FRAME_LIMIT, FRAME_LIMIT, integer=True)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="semm", description="SEMM wrinkle rig, headless")
    sub = p.add_subparsers(dest="command", required=True)
    bake = sub.add_parser("bake", help="bake every wrinkle rig of a .blend to image sequences")
    bake.add_argument("file", nargs="?", help="the .blend (optional inside Blender, where -b loads it)")
    bake.add_argument("--start", type=FRAME, help="first frame (default: the scene's)")
    bake.add_argument("--end", type=FRAME, help="last frame (default: the scene's)")
    bake.add_argument("--out", required=True, help="output folder (one subfolder per rig when several)")
    bake.add_argument("--format", choices=sorted(FORMAT_NAMES), default="exr")
    bake.add_argument("--normals", action="store_true", help="also write tangent-space normal maps")
    bake.add_argument("--layered", action="store_true",
                      help="for a farm: the identity image once and the 256 x 256 change per frame (composed by "
                           "the saved material) instead of full frames at the detail size")
    bake.add_argument("--overwrite", action="store_true", help="rewrite frames already baked")
    bake.add_argument("--object", help="bake only this object")
    bake.add_argument("--save", action="store_true",
                      help="save the .blend afterwards with its materials switched to the baked frames")
    cap = sub.add_parser("import-capture", help="key a FaceShift stream or Live Link Face CSV onto a face")
    cap.add_argument("file", help="the .blend")
    cap.add_argument("capture", help="FaceShift .txt stream or Live Link Face .csv")
    cap.add_argument("--out", required=True, help="where to save the keyed .blend")
    cap.add_argument("--object", help="the face object (default: the only rig, or the only mesh with shape keys)")
    cap.add_argument("--frame-start", type=FRAME, default=1)
    cap.add_argument("--fps", type=argument("--fps", hi=1000, positive=True), help="the capture's rate (default: the scene's)")
    cap.add_argument("--gain", type=argument("--gain", 0, MAX_GAIN), default=1.0, help="scale every channel")
    cap.add_argument("--channel-gain", action="append", default=[], metavar="NAME=GAIN",
                     help="scale one channel, e.g. jawOpen=0.8 (repeatable)")
    eng = sub.add_parser("export-engine", help="write a face's identity, basis textures and mixing for a game engine")
    eng.add_argument("file", help="the .blend")
    eng.add_argument("--out", required=True, help="output folder")
    size = eng.add_mutually_exclusive_group()
    size.add_argument("--components", type=argument("--components", 1, 52, integer=True), default=8,
                      help="basis maps mixed per frame (52: exact; default 8)")
    size.add_argument("--exact", action="store_true", help="all 52 inputs' own maps, exact to half floats (the "
                      "same as --components 52)")
    eng.add_argument("--object", help="the face (default: the only wrinkle rig)")
    demo = sub.add_parser("demo", help="template face, animation, bake, Cycles renders and a contact sheet")
    demo.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    demo.add_argument("--size", type=argument("--size", 16, 4096, integer=True), default=400,
                      help="render size in pixels")
    demo.add_argument("--samples", type=argument("--samples", 1, 4096, integer=True), default=10,
                      help="Cycles samples per pixel")
    demo.add_argument("--detail-size", choices=["256", "512", "1024", "2048", "4096"], default="2048",
                      help="the face's own detail (its identity image)")
    return p


def run(argv: list[str]) -> int:
    """Parse and run a command; the return value is the process exit code."""
    args = parser().parse_args(argv)
    try:
        if args.command == "demo":
            from .demo import run as run_demo
            report = run_demo(Path(args.out), args.size, args.samples, args.detail_size)
            print(f"semm demo: wrote {report['contact_sheet']} and {report['blend']} in {report['seconds']} s")
            return 0

        if args.command == "import-capture":
            return _import_capture(args)

        if args.command == "export-engine":
            return _export_engine(args)

        if args.file:
            path = Path(args.file)
            if not path.is_file():
                raise FileNotFoundError(f"no such .blend file: {path}")
            bpy.ops.wm.open_mainfile(filepath=str(path.resolve()))
        scene = bpy.context.scene
        rigs = [ob for ob in scene.objects if ob.type == "MESH" and ob.semm.is_rig]
        if args.object:
            rigs = [ob for ob in rigs if ob.name == args.object]
        if not rigs:
            raise RigError(f"no wrinkle rig {'named ' + repr(args.object) + ' ' if args.object else ''}"
                               f"in {bpy.data.filepath or 'the open file'}")
        start = scene.frame_start if args.start is None else args.start
        end = scene.frame_end if args.end is None else args.end
        if not args.out.strip():
            raise RigError("--out is empty; name the folder to bake into")
        for ob in rigs:
            out = Path(args.out).resolve()  # the shell's folder, not wherever the .blend is opened next
            out = out / ob.name if len(rigs) > 1 else out
            result = bake_rig(ob, str(out), start, end, FORMAT_NAMES[args.format], args.normals,
                              args.overwrite, use_baked=args.save, layered=args.layered)
            print(f"semm bake: {ob.name}: {result['written']} frames written, {result['skipped']} already done "
                  f"-> {out}")
        if args.save:
            bpy.ops.wm.save_mainfile()
    except Exception as exc:  # the boundary: one line, no traceback
        print(f"semm {args.command}: error: {exc or type(exc).__name__}", file=sys.stderr)
        return 1
    return 0


def _export_engine(args) -> int:
    from .engine_export import export_engine
    if not args.out.strip():
        raise RigError("--out is empty; name the folder to write the engine export into")
    path = Path(args.file)
    if not path.is_file():
        raise FileNotFoundError(f"no such .blend file: {path}")
    bpy.ops.wm.open_mainfile(filepath=str(path.resolve()))
    rigs = [ob for ob in bpy.context.scene.objects if blender_data.is_rig(ob) and args.object in (None, ob.name)]
    if len(rigs) != 1:
        raise RigError(f"found {len(rigs)} wrinkle rigs{' named ' + repr(args.object) if args.object else ''}; "
                       "name one with --object")
    # the shell's folder, made absolute but not resolved: a link named as --out is refused, not written through
    components = N_INPUTS if args.exact else args.components
    written = export_engine(rigs[0], os.path.abspath(args.out), components)
    print(f"semm export-engine: {rigs[0].name}: {components} components{' (exact)' * (components == N_INPUTS)} -> "
          f"{written.parent}")
    return 0


def _import_capture(args) -> int:

    path = Path(args.file)
    if not path.is_file():
        raise FileNotFoundError(f"no such .blend file: {path}")
    bpy.ops.wm.open_mainfile(filepath=str(path.resolve()))
    faces = [ob for ob in bpy.context.scene.objects if ob.type == "MESH" and ob.data.shape_keys]
    if args.object:
        faces = [ob for ob in faces if ob.name == args.object]
    rigged = [ob for ob in faces if ob.semm.is_rig]
    faces = rigged if len(rigged) == 1 else faces
    if len(faces) != 1:
        raise RigError(f"found {len(faces)} candidate faces; name one with --object")
    gains = {}
    for item in args.channel_gain:
        name, _, value = item.partition("=")
        try:
            gains[name] = float(value)  # its range is checked with the others in import_capture
        except ValueError:
            raise RigError(f"--channel-gain {item!r}: give NAME=GAIN, e.g. jawOpen=0.8") from None
    r = import_capture(faces[0], args.capture, args.frame_start, args.fps, args.gain, gains)
    bpy.ops.wm.save_as_mainfile(filepath=str(Path(args.out).resolve()))
    print(f"semm import-capture: {faces[0].name}: {r['frames']} frames on {r['curves']} shape keys, "
          f"{len(r['problems'])} bad lines skipped -> {args.out}")
    return 0
