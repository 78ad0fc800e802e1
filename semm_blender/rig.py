"""Rig logic over bpy: set a mesh up, read its shape keys and age, compute and write its detail map.

The material composes the frame (`change_model.compose`) from two images: the face's static identity at
its detail size (`detail_size`, 256 to 4096: R its map, G its line weight at that size; a 16-bit PNG packed
in the .blend, made once) and the change's three smooth 256 x 256 fields (`DetailModel.fields`), the one
image a frame change writes. Operators (`rig_ops.py`) and the frame handler (`live.py`) are thin callers.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import math
import os
import tempfile
import uuid
from collections import OrderedDict
from pathlib import Path

import bpy
import numpy as np

from semm_model.channel_mapping import ChannelSource, auto_mapping, expression_from_keys, join_keys, split_keys
from semm_model.detail_maps import LINE_WEIGHT_SCALE, MAP_SIZE, PNG_NEUTRAL, from_png16, quantised
from semm_model.errors import InputError, SEMMError
from semm_model.field_cache import MapCache, cache_key
from semm_model.map_files import identity_png

from . import frame_uv, skin_nodes

UV_LAYER = "SEMM"
MATERIAL_NODE_PREFIX = "SEMM "
FRAME_NODE = MATERIAL_NODE_PREFIX + "Frame"  # the material's frame before the edge fade (live or baked)
HEIGHT_NODE = MATERIAL_NODE_PREFIX + "Detail and skin"  # what it displaces by: the frame faded, the skin beyond
FACESCAPE_VERTICES = 11806  # FaceScape's front-face topology (its own UVs are the canonical frame)
GAIN_MAX = 4.0  # a channel's gain, as the panel allows
METRES = 0.001  # mesh units per millimetre assumed for a rig whose face was never measured (older files)
DETAIL_SIZES = ("256", "512", "1024", "2048", "4096")
GENERATED_DETAIL_SIZE = "1024"  # a generated face's default: pores show on a close-up, 2 MB in the .blend
_model = None
CACHE = MapCache()


class RigError(SEMMError):
    """Something about the scene stops the rig; the message says what to do."""


def blend_path(path: str, what: str) -> str:
    """The absolute path a path setting names: `//` relative to the saved .blend, and refused (not resolved
    against the process's working folder) in a file never saved; an empty setting is refused."""
    if not path or not path.strip():
        raise RigError(f"choose {what}")
    if path.startswith("//") and not bpy.data.filepath:
        raise RigError(f"{path} is relative to the .blend, which is not saved yet; save the file first or "
                       f"choose an absolute path for {what}")
    return bpy.path.abspath(path)


def require_local(ob, doing: str) -> None:
    """Refuse to change an object linked from a library .blend: Blender would not save the change, and the
    linked data in memory would be lost on reload."""
    for block in (ob, ob.data, getattr(ob.data, "shape_keys", None)):
        if block is not None and block.library is not None:
            raise RigError(f"{ob.name} is linked from {block.library.filepath}; make it local first "
                           f"(Object > Relations > Make Local) to {doing}")


def owner_id(ob) -> str:
    """The rig's own id, which tags the data it owns (its basis images) where a name would not do (a renamed
    face's old name can be a new face's): a copy (Shift+D) gets a new one, the face it was copied from, which
    holds the id this session, keeps its own."""
    s = ob.semm
    if not s.uid or any(o.semm.uid == s.uid and o.semm.uid_session == str(o.session_uid)
                        for o in bpy.data.objects if o != ob):
        s.uid = uuid.uuid4().hex
    s.uid_session = str(ob.session_uid)
    return s.uid


def require_own_mesh(ob, doing: str) -> None:
    """Refuse to rebuild the material of a mesh another rig also uses (a linked duplicate, Alt+D): the other rig
    would change with it, and no copy of the material can part them (the mesh holds it)."""
    other = next((o for o in other_rigs(ob) if o.data == ob.data), None) if ob.data.users > 1 else None
    if other is not None:
        raise RigError(f"{ob.name} shares its mesh with the rig {other.name} (a linked duplicate); make it single "
                       f"user (Object > Relations > Make Single User > Object & Data) to {doing}")


def other_rigs(ob) -> list:
    """Every rig in the file but `ob` (what could share its data)."""
    return [o for o in bpy.data.objects if o != ob and is_rig(o)]


def make_own(ob) -> list[str]:
    """Give the face its own copy of each material another object also uses (the eyes sharing the skin, a
    Shift+D copy) and of a fields image another rig writes, so its rig never changes another object; returns an
    info line per material copied (nothing for linked data, which the caller refuses: `require_local`)."""
    if ob.library is not None or ob.data.library is not None:
        return []
    notes, materials = [], ob.data.materials
    for mat in dict.fromkeys(m for m in materials if m is not None and m.library is None):
        if mat.users > mat.use_fake_user + sum(m == mat for m in materials):
            copy = mat.copy()
            for i, m in enumerate(materials):
                if m == mat:
                    materials[i] = copy
            notes.append(f"its material {mat.name} is shared with other objects, so it now has its own copy, "
                         f"{copy.name}")
    old = ob.semm.image
    if old is not None and any(o.semm.image == old and o.data != ob.data for o in other_rigs(ob)):  # Alt+D: one map
        ob.semm.image = old.copy()
        ob.semm.image.use_fake_user = True
        for mat in {m for m in materials if m is not None and m.node_tree is not None}:
            for tex in textures(mat.node_tree.nodes, "Detail"):
                if tex.image == old:
                    tex.image = ob.semm.image
    return notes


def release_image(ob, image, held: int = 0) -> None:
    """Remove `image` when only the face uses it (its materials' nodes, its fake user, `held` pointers of the
    face's): never data another object still shows."""
    ours = held + image.use_fake_user + sum(1 for m in ob.data.materials if m is not None and m.node_tree is not None
                                            for n in m.node_tree.nodes if getattr(n, "image", None) == image)
    if image.users <= ours:
        bpy.data.images.remove(image)


def key_path(name: str) -> str:
    """A shape key's data path from its Key, quoted (a name may hold `"` or `\\`)."""
    return f'key_blocks["{bpy.utils.escape_identifier(name)}"]'


def is_rig(ob) -> bool:
    """Whether `ob` is a mesh set up as a wrinkle rig (what the rig operators' polls and the handler ask)."""
    return ob is not None and ob.type == "MESH" and ob.semm.is_rig


def read_array(collection, attr: str, dtype, width: int) -> np.ndarray:
    """`collection.foreach_get(attr)` as a (len, width) array."""
    out = np.empty(len(collection) * width, dtype)
    collection.foreach_get(attr, out)
    return out.reshape(-1, width)


def interactive_threads() -> int:
    """Threads (torch or ONNX Runtime) for a host someone works in: half the cores, at most 4 (`SEMM_THREADS`
    overrides). Blender, its renders and other tools share the cores, and torch's default of every core runs
    many times slower as soon as one of them is busy (its threads wait on each other)."""
    try:
        return max(1, int(os.environ["SEMM_THREADS"]))
    except (KeyError, ValueError):
        return max(1, min(4, (os.cpu_count() or 2) // 2))


def model():
    """The detail model every rig uses: the bundled default, loaded once per session (on torch when it is
    installed, else on ONNX Runtime), unless `set_model` chose."""
    if _model is None:
        from semm_model import DetailModel
        set_model(DetailModel.load(threads=interactive_threads()))
    return _model


def model_loaded() -> bool:
    """Whether a model is in memory (a baked sequence plays without one)."""
    return _model is not None


def set_model(detail_model) -> None:
    """Make `detail_model` (a DetailModel; None: the bundled default, on next use) the one every rig uses, with
    `interactive_threads()`; cached maps of the previous model are dropped."""
    global _model
    if detail_model is not None and detail_model.backend == "torch":
        import torch
        torch.set_num_threads(interactive_threads())
    _model = detail_model
    CACHE.clear()
    _DECODED.clear()


# ----------------------------------------------------------------------------- identity

def detail_size(ob: bpy.types.Object) -> int:
    """The side of the face's static identity image: its detail size setting."""
    return int(ob.semm.detail_size)


def identity_source(ob: bpy.types.Object):
    """The maps the identity is encoded from (`IdentityMaps`), as the settings name them, at the detail size:
    a map file (resampled to it) or a generated person (its micro detail drawn at it)."""
    from semm_model.identity import IdentityMaps  # the teacher: loaded on first use
    s = ob.semm
    if s.identity_source == "FILE":
        found = IdentityMaps.from_file(blend_path(s.identity_file, "an identity map file (16-bit PNG or EXR)"))
        return found.resized(detail_size(ob))
    return IdentityMaps.generated(s.identity_seed, s.identity_age, s.features, size=detail_size(ob))


def sketched_lines(ob: bpy.types.Object) -> np.ndarray | None:
    """The line map the identity was encoded with in place of its source's (a sketch's, an import's), or None."""
    from semm_model.line_maps import unpack_lines
    return unpack_lines(ob.semm.identity_lines) if ob.semm.identity_lines else None


def identity_lines(ob: bpy.types.Object) -> np.ndarray:
    """The identity's current line map: the one its code remembers (a sketch's edited lines included)."""
    lines = identity(ob).lines
    if lines is not None:
        return lines
    lines = sketched_lines(ob)
    return identity_source(ob).lines if lines is None else lines


def encode_identity(ob: bpy.types.Object, lines: np.ndarray | None = None) -> None:
    """Encode the identity the settings name, with `lines` as its line map (default: the source's own, which
    drops sketch edits), and store it on the object (`store_identity`)."""
    store_identity(ob, model().encode_identity(identity_source(ob), lines), lines)  # the source read once


def store_identity(ob: bpy.types.Object, code, lines: np.ndarray | None) -> None:
    """Store `code` on the object (saved in the .blend) with the line map it carries (None: the source's own).
    The code and line map it replaces are kept, so `restore_previous_identity` undoes the change."""
    from semm_model.line_maps import pack_lines
    s = ob.semm
    s.identity_code_previous, s.identity_lines_previous = s.identity_code, s.identity_lines
    s.identity_code = base64.b64encode(code.to_bytes()).decode("ascii")
    s.identity_lines = "" if lines is None else pack_lines(lines)
    digest = code_digest(ob)
    _remember(digest, _with_identity_image(ob, code, digest))  # the next frame needs no decoding


def features_changed(ob: bpy.types.Object) -> None:
    """After the Feature outlines slider moved: a generated identity is rendered again at the new strength
    (its sketched lines kept), and the map updates."""
    s = ob.semm
    if not s.is_rig:
        return
    if s.identity_source == "GENERATED":
        encode_identity(ob, lines=sketched_lines(ob))
    update(ob)


def restore_previous_identity(ob: bpy.types.Object) -> None:
    """Swap the identity with the one before the last encode (so a second call redoes the edit)."""
    s = ob.semm
    if not s.identity_code_previous:
        raise RigError(f"{ob.name} has no earlier identity to go back to")
    s.identity_code, s.identity_code_previous = s.identity_code_previous, s.identity_code
    s.identity_lines, s.identity_lines_previous = s.identity_lines_previous, s.identity_lines
    identity(ob)  # its identity image is made again for it


def detail_size_changed(ob: bpy.types.Object) -> None:
    """After the Detail size setting changed: the identity image is made again at the new size (the code,
    which is 256, stays), and the map updates."""
    if ob.semm.is_rig:
        identity(ob)
        update(ob)


_DECODED: OrderedDict[bytes, object] = OrderedDict()  # code digest -> DetailCode (or its RigError), the few in use


def digest_of(code_text: str) -> str:
    """A short hex digest of a stored identity code (codes hold maps: 200 kB is too long to key on)."""
    return hashlib.blake2b(code_text.encode("utf-8"), digest_size=16).hexdigest()


def code_digest(ob: bpy.types.Object) -> bytes:
    """The stored identity code's digest, which the code's setter keeps (`properties`): hashing the code on
    every frame cost 0.6 ms; a file from before it has none, and gets it here."""
    s = ob.semm
    if not s.identity_digest and s.identity_code:
        s.identity_digest = digest_of(s.identity_code)
    return bytes.fromhex(s.identity_digest)


def identity(ob: bpy.types.Object, digest: bytes | None = None):
    """The object's DetailCode, decoded once per stored code (base64, zlib and its line weight are not
    redone on every frame; nor is a failed decode: its error is remembered)."""
    from semm_model.model import DetailCode  # the model: loaded on first use, not when Blender starts
    if not ob.semm.identity_code:
        raise RigError(f"{ob.name} has no identity code; run Setup Rig (semm.setup_rig) again")
    digest = code_digest(ob) if digest is None else digest
    if digest not in _DECODED:
        try:
            code = DetailCode.from_bytes(base64.b64decode(ob.semm.identity_code, validate=True))
        except (binascii.Error, ValueError, InputError) as exc:  # UnicodeEncodeError is a ValueError
            _remember(digest, RigError(f"{ob.name}'s stored identity code is corrupt ({exc}); run Setup Rig "
                                       "(semm.setup_rig) again"))
        else:
            _remember(digest, _with_identity_image(ob, code, digest))
    _DECODED.move_to_end(digest)
    found = _DECODED[digest]
    if isinstance(found, RigError):
        raise RigError(str(found))
    if found.size != detail_size(ob):  # the Detail size setting changed
        found = _with_identity_image(ob, found, digest)
        _remember(digest, found)
    image = ob.semm.identity_image
    if image is None or image.get("semm_code") != digest.hex():  # e.g. an undo brought back an earlier code
        ob.semm.identity_image = _write_identity_image(ob, found.detail, found.detail_line_weight, digest)
    return found


def _with_identity_image(ob: bpy.types.Object, code, digest: bytes):
    """`code` with the face's detail at its detail size, as its identity image holds it: read back when the
    image was made for this code at this size (a reopened file), else made (`fine_identity`) and written."""
    from semm_model.detail_maps import check_map
    image, size = ob.semm.identity_image, detail_size(ob)
    if image is not None and tuple(image.size) == (size, size) and image.get("semm_code") == digest.hex():
        pixels = _image_rgb(image)
        detail, weight = (from_png16(pixels[..., k]) for k in (0, 1))
        return code.with_detail(check_map(detail, size=None), weight * LINE_WEIGHT_SCALE)
    detail, weight = fine_identity(ob, code)
    ob.semm.identity_image = _write_identity_image(ob, detail, weight, digest)
    return code.with_detail(quantised(detail), quantised(weight / LINE_WEIGHT_SCALE) * LINE_WEIGHT_SCALE)


def fine_identity(ob: bpy.types.Object, code) -> tuple[np.ndarray, np.ndarray]:
    """The face's map at its detail size for `code` and its line weight there: the code's own `detail` when it
    has it at that size (just encoded), else the source's, with the code's sketched lines edited in at that
    size where they differ from the source's."""
    from semm_model.change_model import line_weight
    size = detail_size(ob)
    if code.size == size:
        return (code.detail if code.detail is not None else code.displacement), code.detail_line_weight
    return identity_source(ob).detail_with(code.lines), line_weight(code.lines, size)


def _image_rgb(image: bpy.types.Image) -> np.ndarray:
    """An image's pixels as (H, W, 4) float32, row 0 at the top of the frame."""
    w, h = image.size
    out = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(out)
    return out.reshape(h, w, 4)[::-1]


def _write_identity_image(ob: bpy.types.Object, detail: np.ndarray, weight: np.ndarray, digest: bytes):
    """The identity image `SEMM identity <face>`: a 16-bit RGB PNG (R the map, G the line weight halved)
    packed in the .blend, tagged with the code it was made for; replaces the face's previous one."""
    name, size = f"SEMM identity {ob.name}", detail.shape[0]
    if ob.semm.identity_image is not None:  # only this rig uses it: replaced, not piled up in the .blend
        release_image(ob, ob.semm.identity_image, held=1)
    image = packed_image(name, identity_png(detail, weight), size, ".png")  # PNG row 0 is the image's top
    image["semm_code"] = digest.hex()
    for mat in {m for m in ob.data.materials if m is not None and m.node_tree is not None}:
        set_images(mat.node_tree.nodes, "Identity", image)
        fields = mat.node_tree.nodes.get(MATERIAL_NODE_PREFIX + "Detail")
        if fields is not None:  # above 256 the fields are read B-spline cubic, as `compose` upsamples them
            fields.interpolation = "Linear" if size == MAP_SIZE else "Cubic"
    return image


def packed_image(name: str, data: bytes, size: int, suffix: str, alpha_mode: str = "NONE") -> bpy.types.Image:
    """A Non-Color image read from the file bytes `data` (a 16-bit PNG, a half-float EXR) packed in the .blend,
    never from disk, kept with a fake user so it saves with the file."""
    image = bpy.data.images.new(name, size, size, alpha=alpha_mode != "NONE", float_buffer=True)
    image.pack(data=data, data_len=len(data))
    image.source, image.filepath_raw = "FILE", f"//{name}{suffix}"
    image.colorspace_settings.name = "Non-Color"
    image.alpha_mode = alpha_mode
    image.use_fake_user = True
    return image


def _remember(digest: bytes, code) -> None:
    _DECODED[digest] = code
    while len(_DECODED) > 8:
        _DECODED.popitem(last=False)


# ----------------------------------------------------------------------------- per frame

def mapping(ob: bpy.types.Object) -> list[ChannelSource]:
    """The rig's channel table: each channel's shape keys and its gain, clamped as the panel clamps (0 to
    GAIN_MAX), refused when an F-curve key or a script made it NaN."""
    out, names = [], ob.data.shape_keys.key_blocks if ob.data.shape_keys else {}
    for c in ob.semm.channels:
        if not math.isfinite(c.gain):
            raise RigError(f"{ob.name}'s gain of channel {c.name} is {c.gain} (set by an F-curve key or a script); "
                           f"key a number between 0 and {GAIN_MAX:g}")
        text = c.shape_keys  # a text from before the escaping that names one key whole ("mouth,Smile") is it
        keys = (text,) if "\\" not in text and "," in text and text in names else split_keys(text)
        out.append(ChannelSource(c.index, keys, min(max(c.gain, 0.0), GAIN_MAX)))
    return out


def shape_key_values(ob: bpy.types.Object) -> dict[str, float]:
    keys = ob.data.shape_keys
    return {kb.name: kb.value for kb in keys.key_blocks[1:]} if keys else {}


def setting(ob: bpy.types.Object, name: str) -> float:
    """A number setting of the rig as the rig uses it: clamped to its property's limits, as the panel clamps
    (an F-curve key or a script can set anything), and refused when it is not a number."""
    value, prop = getattr(ob.semm, name), ob.semm.bl_rna.properties[name]
    if not math.isfinite(value):
        raise RigError(f"{ob.name}'s {prop.name} is {value} (set by an F-curve key or a script); key a number "
                       f"between {prop.hard_min:g} and {prop.hard_max:g}")
    return min(max(value, prop.hard_min), prop.hard_max)


def frame_inputs(ob: bpy.types.Object) -> tuple[tuple, np.ndarray]:
    """What the current frame's map depends on besides the model: (a hashable key of the identity code's
    digest, the rounded expression and age; the expression itself)."""
    expression = expression_from_keys(mapping(ob), shape_key_values(ob))
    return cache_key(code_digest(ob), expression, setting(ob, "age"), setting(ob, "features")), expression


def model_id() -> str:
    """Which model makes the maps: its file (with size and time) or its description; for bake manifests."""
    info = model().info
    path = Path(info.get("path", ""))
    if path.is_file():
        st = path.stat()
        return f"{path.resolve()}:{st.st_size}:{st.st_mtime_ns}"
    return repr(sorted((k, str(v)) for k, v in info.items()))


def current_fields(ob: bpy.types.Object, inputs: tuple[tuple, np.ndarray] | None = None) -> np.ndarray:
    """The change's three fields (3, 256, 256) for the object's current shape keys and age (`DetailModel.fields`);
    a view of the cached pixels. `inputs`: `frame_inputs(ob)` when the caller has them already."""
    return _field_pixels(ob, inputs).reshape(MAP_SIZE, MAP_SIZE, 4)[::-1, :, :3].transpose(2, 0, 1)


def _field_pixels(ob: bpy.types.Object, inputs: tuple[tuple, np.ndarray] | None = None) -> np.ndarray:
    """The current fields as the fields image's flat RGBA pixels (Blender's rows, bottom first), cached: a
    frame the cache has costs one `foreach_set`."""
    key, expression = frame_inputs(ob) if inputs is None else inputs
    m = model()
    return CACHE.get(key, lambda: field_pixels(m.fields(identity(ob, key[0]), expression=expression,
                                                        age=setting(ob, "age"), features=key[3])))


def field_pixels(fields: np.ndarray) -> np.ndarray:
    """Three fields (3, 256, 256) as an image's flat RGBA float32 pixels; Blender's row 0 is the bottom of the
    image, ours the top."""
    rgba = np.ones((MAP_SIZE, MAP_SIZE, 4), np.float32)
    for k in range(3):
        rgba[..., k] = fields[k, ::-1]
    return rgba.ravel()


def current_map(ob: bpy.types.Object, inputs: tuple[tuple, np.ndarray] | None = None) -> np.ndarray:
    """The detail map the material shows (detail size square, model units) for the current shape keys and
    age: the identity image's map composed with the current fields, as the material composes them."""
    from semm_model.change_model import compose
    key = frame_inputs(ob) if inputs is None else inputs
    code = identity(ob, key[0][0])
    return compose(current_fields(ob, key), code.detail, code.detail_line_weight)


def shown_map(ob: bpy.types.Object) -> np.ndarray:
    """The map the material shows now, composed in numpy from its two images as its nodes compose them."""
    from semm_model.change_model import compose
    s = ob.semm
    if s.identity_image is None or s.image is None:
        raise RigError(f"{ob.name}'s detail images were deleted; run Setup Wrinkle Rig again to recreate them")
    own = _image_rgb(s.identity_image)
    fields = np.ascontiguousarray(_image_rgb(s.image)[..., :3].transpose(2, 0, 1))
    return compose(fields, from_png16(own[..., 0]), from_png16(own[..., 1]) * LINE_WEIGHT_SCALE)


def write_fields(image: bpy.types.Image, pixels: np.ndarray) -> None:
    """The fields' RGBA pixels (`field_pixels`) in one `foreach_set`."""
    if tuple(image.size) != (MAP_SIZE, MAP_SIZE):
        raise RigError(f"detail image {image.name} is {image.size[0]} x {image.size[1]}; it must be 256 x 256 "
                       "(run Setup Rig again to recreate it)")
    image.pixels.foreach_set(pixels)
    image.update()


def update(ob: bpy.types.Object) -> None:
    """Recompute and write the object's change fields now. Shader image nodes read the new pixels without any
    depsgraph tag (only a Displace modifier would need `ob.update_tag()`), so none is sent."""
    if ob.semm.image is None:
        raise RigError(f"{ob.name}'s detail image was deleted; run Setup Wrinkle Rig again to recreate it")
    if not ob.semm.live:  # a baked rig's files (a live rig's images are packed or generated: per frame, no check)
        check_images(ob)
    write_fields(ob.semm.image, _field_pixels(ob))
    if ob.semm.shader_rig:  # a new identity, detail size, features or gain: its basis is made again
        from .shader_rig import use_shader_rig
        use_shader_rig(ob, ob.semm.shader_components)


def check_images(ob: bpy.types.Object) -> None:
    """Refuse when an image the rig's material reads from disk is gone (a layered bake's identity file deleted
    or moved): the face would render without it, and nothing would say so."""
    for mat in {m for m in ob.data.materials if m is not None and m.node_tree is not None}:
        for node in [t for label in ("Identity", "Detail", "Baked") for t in textures(mat.node_tree.nodes, label)]:
            image = node.image  # the textures a bake points at files (the live ones are packed or generated)
            if image is None or image.packed_file is not None or image.source not in {"FILE", "SEQUENCE"}:
                continue
            path = bpy.path.abspath(image.filepath, library=image.library)
            if not os.path.isfile(path) or (image.source == "FILE" and not any(image.size)):
                raise RigError(f"{ob.name}'s material reads {image.name} from {path}, which is missing or "
                               "unreadable; put the file back or bake again")


# ----------------------------------------------------------------------------- setup

def setup(ob: bpy.types.Object, notes: list | None = None) -> list[str]:
    """Make `ob` a wrinkle rig: image, material nodes, channel mapping, identity code. Returns warnings; `notes`
    gets a line per shared material the face was given its own copy of."""
    if ob is None or ob.type != "MESH":
        raise RigError("select a mesh object (the face) first")
    require_local(ob, "set it up as a wrinkle rig")
    require_own_mesh(ob, "set it up as a wrinkle rig")
    (notes if notes is not None else []).extend(make_own(ob))
    if ob.semm.shader_rig:  # set up again: live, as a new rig
        from .shader_rig import remove
        remove(ob)
        ob.semm.shader_rig = False
    me = ob.data
    if not me.uv_layers:
        raise RigError(f"{ob.name} has no UV map; the rig needs a '{UV_LAYER}' UV layer in the canonical frame: "
                       "make it from the face's landmarks (semm.make_semm_uv)")
    if UV_LAYER not in me.uv_layers:
        raise RigError(f"{ob.name} has no '{UV_LAYER}' UV layer mapping the face onto the canonical frame; "
                       "make it from the face's landmarks (semm.make_semm_uv) or use the template face")
    warnings = []
    names = [kb.name for kb in me.shape_keys.key_blocks[1:]] if me.shape_keys else []
    if not names:
        warnings.append(f"{ob.name} has no shape keys: the wrinkles follow age only until you add the 51 "
                        "expression keys (Add the 51 Expression Keys) and sculpt or key them")
    s = ob.semm
    owner_id(ob)  # the id that tags what the rig owns (a copy made later gets its own)
    s.channels.clear()
    for src in auto_mapping(names):
        c = s.channels.add()
        c.index, c.shape_keys, c.gain = src.index, join_keys(src.keys), src.gain
        c.name = src.name
    matched = sum(1 for c in s.channels if c.shape_keys)
    if names and matched == 0:
        warnings.append("no shape key name matched an expression channel; map them by hand in the panel")
    # FaceScape's own topology shows its base-mesh residue (lid, lip, nostril outlines) as its scans do;
    # a mesh that models its own features would get them engraved
    s.features = 1.0 if len(me.vertices) == FACESCAPE_VERTICES else 0.0
    if not s.is_rig:  # set up again: the detail size chosen (and a scan's map written at) stays
        s.detail_size = default_detail_size(ob)
    try:
        s.units_per_mm = measure_face(ob)
    except SEMMError as exc:
        s.units_per_mm = 0.0
        warnings.append(f"{exc}; until then the wrinkle depth assumes a head modelled in metres")
    if s.image is None or any(o.semm.image == s.image for o in other_rigs(ob)):  # never another rig's image
        s.image = bpy.data.images.new(f"SEMM detail {ob.name}", MAP_SIZE, MAP_SIZE, alpha=True, float_buffer=True)
    s.image = map_image(s.image.name, float_buffer=True)
    _material(ob, None, s.image)
    encode_identity(ob)  # makes the identity image, which the material's Identity node then reads
    apply_strength(ob)
    s.is_rig = True
    update(ob)
    return warnings


def add_expression_keys(ob: bpy.types.Object) -> int:
    """Add an empty shape key, named as its channel (ARKit), for each channel no key of the face drives, and map
    them on a rig: a head without shape keys previews expressions once they are sculpted or keyed. Returns how
    many were added."""
    from semm_model.vocabulary import CHANNELS
    if ob is None or ob.type != "MESH":
        raise RigError("select a mesh object (the face) first")
    require_local(ob, "add shape keys to it")
    if ob.data.shape_keys is None:
        ob.shape_key_add(name="Basis", from_mix=False)
    driven = {src.index for src in auto_mapping(kb.name for kb in ob.data.shape_keys.key_blocks[1:]) if src.keys}
    if ob.semm.is_rig:
        driven |= {c.index for c in ob.semm.channels if c.shape_keys}
    added = []
    for c in CHANNELS:
        if c.index not in driven:
            kb = ob.shape_key_add(name=c.arkit, from_mix=False)
            kb.value = 0.0  # a new key starts at 1: 51 at once would show every expression at full strength
            added.append(kb.name)
    if ob.semm.is_rig:
        found = {src.index: src.keys for src in auto_mapping(added)}
        for c in ob.semm.channels:
            if not c.shape_keys and found.get(c.index):
                c.shape_keys = join_keys(found[c.index])
        update(ob)  # a shader rig's drivers are made again for the new keys
    return len(added)


def default_detail_size(ob: bpy.types.Object) -> str:
    """A face's detail size at setup: a map file's own size (a scan's), else GENERATED_DETAIL_SIZE."""
    from semm_model.identity import IdentityMaps
    s = ob.semm
    if s.identity_source == "FILE" and s.identity_file:
        return str(IdentityMaps.from_file(blend_path(s.identity_file, "an identity map file (16-bit PNG or EXR)")).size)
    return GENERATED_DETAIL_SIZE


def map_image(name: str, float_buffer: bool) -> bpy.types.Image:
    """The 256 x 256 Non-Color image `name` (detail or line map), recreated if its size or depth is wrong;
    kept with a fake user so it saves with the file."""
    image = bpy.data.images.get(name)
    if image is not None and (tuple(image.size) != (MAP_SIZE, MAP_SIZE) or image.is_float != float_buffer):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, MAP_SIZE, MAP_SIZE, alpha=True, float_buffer=float_buffer)
    image.colorspace_settings.name = "Non-Color"
    image.use_fake_user = True
    return image


def mesh_triangles(me: bpy.types.Mesh, uv_layer: str = UV_LAYER) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mesh as vertices (V, 3), its loop triangles' vertex ids (T, 3) and their corners' UVs on `uv_layer`
    (T, 3, 2), float64, in the object's local space."""
    me.calc_loop_triangles()
    co = read_array(me.vertices, "co", np.float32, 3).astype(np.float64)
    tv = read_array(me.loop_triangles, "vertices", np.int32, 3)
    tl = read_array(me.loop_triangles, "loops", np.int32, 3)
    uv = read_array(me.uv_layers[uv_layer].uv, "vector", np.float32, 2).astype(np.float64)
    return co, tv, uv[tl]


def measure_face(ob: bpy.types.Object) -> float:
    """The face's mesh units per millimetre, from where its SEMM layout puts the eye corners (see
    `canonical_frame.units_per_mm`)."""
    from semm_model.canonical_frame import units_per_mm
    co, tv, corner_uv = mesh_triangles(ob.data)
    return units_per_mm(corner_uv, co[tv])


def displacement_scale(ob: bpy.types.Object) -> float:
    """Mesh units of displacement per model unit: Depth times the face's measured mesh units per millimetre."""
    return setting(ob, "depth_mm") * (ob.semm.units_per_mm or METRES)


def apply_strength(ob: bpy.types.Object, strength: float | None = None) -> None:
    """Set the material's displacement (object space) and bump (world space) to `strength` mesh units per
    model unit (default: the rig's own), so the wrinkles keep their depth in millimetres at any object scale."""
    strength = displacement_scale(ob) if strength is None else strength
    world = float(np.mean([abs(x) for x in ob.matrix_world.to_scale()]))
    for mat in {m for m in ob.data.materials if m is not None}:
        nodes = mat.node_tree.nodes
        for name, socket, value in (("Displacement", "Scale", strength), ("Bump", "Distance", strength * world)):
            node = nodes.get(MATERIAL_NODE_PREFIX + name)
            if node is not None:
                node.inputs[socket].default_value = value


def _material(ob, identity_image, image) -> None:
    """The frame composed from the identity and fields images on the SEMM UV (`_composed`) -> Displacement
    (Cycles) and Bump (EEVEE, viewport), in every slot (an empty slot gets a new material, a material without
    an output node gets one)."""
    materials = ob.data.materials
    if not materials or None in list(materials):
        skin = bpy.data.materials.new(f"{ob.name} skin")
        if not materials:
            materials.append(skin)
        for i, mat in enumerate(list(materials)):
            if mat is None:
                materials[i] = skin
    for mat in set(materials):
        if mat.node_tree is None:
            mat.use_nodes = True
        nt = mat.node_tree
        for node in [n for n in nt.nodes if n.name.startswith(MATERIAL_NODE_PREFIX)]:
            nt.nodes.remove(node)
        out = output_node(nt)
        bsdf = next((n for n in nt.nodes if n.type == "BSDF_PRINCIPLED"), None)
        n = frame_uv.Nodes(nt, MATERIAL_NODE_PREFIX)
        uv = n.new("ShaderNodeUVMap", "UV", (-1900, -300), uv_map=UV_LAYER).outputs["UV"]
        weight = frame_uv.fade(n, uv)
        frame = _composed(n, *frame_uv.frame_uvs(n, uv), identity_image, image)
        micro = skin_nodes.micro_height(n, skin_tile_image(ob.semm.identity_age), ob.semm.units_per_mm or METRES)
        beyond = n.math("Frame less skin", "SUBTRACT", frame, micro, at=(-450, -350))
        height = n.math(HEIGHT_NODE[len(MATERIAL_NODE_PREFIX):], "MULTIPLY_ADD", beyond, weight, micro, at=(-300, -300))
        disp = n.new("ShaderNodeDisplacement", "Displacement", (-300, -450), space="OBJECT")
        disp.inputs["Midlevel"].default_value = 0.0
        nt.links.new(height, disp.inputs["Height"])
        nt.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
        if bsdf is not None:
            bump = n.new("ShaderNodeBump", "Bump", (-300, -150))
            nt.links.new(height, bump.inputs["Height"])
            nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
        mat.displacement_method = "BOTH"


def _composed(n, uv_a, uv_b, weight_a, uv_fields, identity_image, fields_image):
    """The frame in nodes, as `change_model.compose`: identity + S + P * weight + D * identity, the identity
    image's R and G read back from 16 bits (value * 65535 / 32768 - 1), each from the two copies of
    `continuation.copies` (`SEMM Identity`, `SEMM Identity B`) blended, the fields image's RGB as they are at
    the continuous fields UV; then FRAME_NODE mixes in a baked full-size sequence (`SEMM Baked`, `SEMM Baked B`;
    its factor 0 while live, 1 baked)."""
    def texture(label, image, uv, y):
        tex = n.new("ShaderNodeTexImage", label, (-1300, y), image=image, interpolation="Linear", extension="EXTEND")
        n.nt.links.new(uv, tex.inputs["Vector"])
        split = n.new("ShaderNodeSeparateColor", label + " channels", (-1100, y))
        n.nt.links.new(tex.outputs["Color"], split.inputs["Color"])
        return split.outputs

    unit = 65535.0 / PNG_NEUTRAL
    own, weight = [], []
    for suffix, uv, y in (("", uv_a, -200), (" B", uv_b, -350)):
        ident = texture("Identity" + suffix, identity_image, uv, y)
        own.append(n.math("Identity map" + suffix, "MULTIPLY_ADD", ident[0], unit, -1.0, at=(-950, y)))
        weight.append(n.math("Line weight" + suffix, "MULTIPLY_ADD", ident[1], unit * LINE_WEIGHT_SCALE,
                             -LINE_WEIGHT_SCALE, at=(-950, y - 60)))
    fields = texture("Detail", fields_image, uv_fields, -500)
    own = frame_uv.blend(n, "Identity copies", *own, weight_a, at=(-800, -150))
    weight = frame_uv.blend(n, "Line weight copies", *weight, weight_a, at=(-800, -400))
    lines = n.math("Change on lines", "MULTIPLY_ADD", fields[1], weight, fields[0], at=(-600, -300))
    grown = n.math("Own map grown", "MULTIPLY_ADD", own, fields[2], own, at=(-600, -450))
    composed = n.math("Composed", "ADD", lines, grown, at=(-500, -350))
    baked = []
    for suffix, uv, y in (("", uv_a, -700), (" B", uv_b, -850)):
        tex = n.new("ShaderNodeTexImage", "Baked" + suffix, (-1300, y), interpolation="Linear", extension="EXTEND")
        n.nt.links.new(uv, tex.inputs["Vector"])
        baked.append(tex.outputs["Color"])
    mix = n.new("ShaderNodeMix", "Frame", (-400, -450), data_type="FLOAT")
    mix.inputs["Factor"].default_value = 0.0
    n.set(mix.inputs["A"], composed)
    n.set(mix.inputs["B"], frame_uv.blend(n, "Baked copies", *baked, weight_a, at=(-800, -750)))
    return mix.outputs["Result"]


def textures(nodes, label: str) -> list:
    """The material's texture nodes `label` and its second copy (`label B`), those it has."""
    return [nodes[n] for n in (MATERIAL_NODE_PREFIX + label, MATERIAL_NODE_PREFIX + label + " B") if n in nodes]


def set_images(nodes, label: str, image) -> None:
    """Put `image` in the material's texture `label` and its second copy (`label B`) where it has one."""
    for tex in textures(nodes, label):
        tex.image = image


def skin_tile_image(age: float) -> bpy.types.Image:
    """The seamless skin tile at `age` (whole years) as a packed half-float image, made once and shared by the
    rigs of that age (`skin_micro.skin_tile`, read by `skin_nodes`)."""
    from semm_model.map_files import write_exr_channels
    from semm_model.skin_micro import TILE_PX, skin_tile
    years = int(round(age))
    name = f"SEMM skin tile {years}"
    if bpy.data.images.get(name) is not None:
        return bpy.data.images[name]
    with tempfile.TemporaryDirectory(prefix="semm_skin_") as tmp:
        path = Path(tmp) / "tile.exr"
        write_exr_channels(path, {"Y": skin_tile(float(years))}, half=True)
        return packed_image(name, path.read_bytes(), TILE_PX, ".exr")


def output_node(nt) -> bpy.types.Node:
    """The material's output node (its active one where several), made when it has none."""
    outputs = [n for n in nt.nodes if n.type == "OUTPUT_MATERIAL"]
    if not outputs:
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        out.location = (300, 0)
        return out
    return next((n for n in outputs if n.is_active_output), outputs[0])
