"""The face's identity as stored on it: its code (saved in the .blend), the code before, and the identity image.

The identity image (the face's map and line weight at its detail size, packed) is made when the identity
changes (`store_identity`, `restore_previous_identity`, `sync_identity_image`), never while a frame is read:
`stored_code` decodes, `detailed_code` reads the image back.
"""

from __future__ import annotations

import base64
import binascii
import hashlib

import bpy
import numpy as np

from semm_model.maps.detail_maps import LINE_WEIGHT_SCALE, MAP_SIZE, from_png16, quantised
from semm_model.io.map_files import identity_png
from semm_model.errors import InputError

from .blender_data import RigError, blend_path, face_materials, image_pixels, packed_image, release_image
from .material import MATERIAL_NODE_PREFIX, set_images
from .rig_settings import detail_size
from .session import CODE_CACHE, model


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
    from semm_model.maps.line_maps import unpack_lines
    return unpack_lines(ob.semm.identity_lines) if ob.semm.identity_lines else None


def identity_lines(ob: bpy.types.Object) -> np.ndarray:
    """The identity's current line map: the one its code remembers (a sketch's edited lines included)."""
    lines = stored_code(ob).lines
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
    from semm_model.maps.line_maps import pack_lines
    s = ob.semm
    s.identity_code_previous, s.identity_lines_previous = s.identity_code, s.identity_lines
    s.identity_code = base64.b64encode(code.to_bytes()).decode("ascii")
    s.identity_lines = "" if lines is None else pack_lines(lines)
    _make_identity_image(ob, code, code_digest(ob))  # and the next frame needs no decoding


def restore_previous_identity(ob: bpy.types.Object) -> None:
    """Swap the identity with the one before the last encode (so a second call redoes the edit)."""
    s = ob.semm
    if not s.identity_code_previous:
        raise RigError(f"{ob.name} has no earlier identity to go back to")
    s.identity_code, s.identity_code_previous = s.identity_code_previous, s.identity_code
    s.identity_lines, s.identity_lines_previous = s.identity_lines_previous, s.identity_lines
    sync_identity_image(ob)  # its identity image is made again for it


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


def stored_code(ob: bpy.types.Object, digest: bytes | None = None):
    """The object's stored DetailCode (its 256 map, no finer detail: what a frame's fields need), decoded once
    per stored code (base64, zlib and its checks are not redone on every frame; nor is a failed decode: its
    error is remembered). `digest`: `code_digest(ob)` when the caller has it."""
    from semm_model.model import DetailCode  # the model: loaded on first use, not when Blender starts
    if not ob.semm.identity_code:
        raise RigError(f"{ob.name} has no identity code; run Setup Rig (semm.setup_rig) again")

    def decode():
        try:
            return DetailCode.from_bytes(base64.b64decode(ob.semm.identity_code, validate=True))
        except (binascii.Error, ValueError, InputError) as exc:  # UnicodeEncodeError is a ValueError
            return RigError(f"{ob.name}'s stored identity code is corrupt ({exc}); run Setup Rig "
                            "(semm.setup_rig) again")

    found = CODE_CACHE.get(code_digest(ob) if digest is None else digest, decode)
    if isinstance(found, RigError):
        raise RigError(str(found))
    return found


def detailed_code(ob: bpy.types.Object, digest: bytes | None = None):
    """The object's DetailCode with the face's detail at its detail size, as its identity image holds it (read
    back once per code and size): what the composed map, the shader rig and an engine export use. Refused when
    the image is not this identity's (`sync_identity_image` makes it, when the identity changes)."""
    from semm_model.maps.detail_maps import check_map
    digest = code_digest(ob) if digest is None else digest
    code = stored_code(ob, digest)
    image, size = ob.semm.identity_image, detail_size(ob)
    if not _image_holds(image, digest, size):
        raise RigError(f"{ob.name}'s identity image is missing or not made for its identity; click Update to "
                       "make it again")

    def read_back():
        pixels = image_pixels(image)
        detail, weight = (from_png16(pixels[..., k]) for k in (0, 1))
        return code.with_detail(check_map(detail, size=None), weight * LINE_WEIGHT_SCALE)

    return CODE_CACHE.get((digest, size), read_back)


def sync_identity_image(ob: bpy.types.Object) -> None:
    """Make the identity image again where it is not the stored identity's at the detail size: the detail size
    changed, an undo brought back an earlier code, a file from before the image, an image deleted."""
    digest = code_digest(ob)
    code = stored_code(ob, digest)
    if not _image_holds(ob.semm.identity_image, digest, detail_size(ob)):
        _make_identity_image(ob, code, digest)


def _image_holds(image, digest: bytes, size: int) -> bool:
    """Whether `image` is the identity image made for the code of `digest` at `size`."""
    return image is not None and tuple(image.size) == (size, size) and image.get("semm_code") == digest.hex()


def _make_identity_image(ob: bpy.types.Object, code, digest: bytes) -> None:
    """Write the face's identity image for `code` at its detail size (`fine_identity`), and remember the code
    with that detail, as the image holds it, for the frames and maps that follow."""
    detail, weight = fine_identity(ob, code)
    ob.semm.identity_image = _write_identity_image(ob, detail, weight, digest)
    fine = code.with_detail(quantised(detail), quantised(weight / LINE_WEIGHT_SCALE) * LINE_WEIGHT_SCALE)
    CODE_CACHE.get(digest, lambda: fine)
    CODE_CACHE.get((digest, detail_size(ob)), lambda: fine)


def fine_identity(ob: bpy.types.Object, code) -> tuple[np.ndarray, np.ndarray]:
    """The face's map at its detail size for `code` and its line weight there: the code's own `detail` when it
    has it at that size (just encoded), else the source's, with the code's sketched lines edited in at that
    size where they differ from the source's."""
    from semm_model.change_model import line_weight
    size = detail_size(ob)
    if code.size == size:
        return (code.detail if code.detail is not None else code.displacement), code.detail_line_weight
    return identity_source(ob).detail_with(code.lines), line_weight(code.lines, size)


def _write_identity_image(ob: bpy.types.Object, detail: np.ndarray, weight: np.ndarray, digest: bytes):
    """The identity image `SEMM identity <face>`: a 16-bit RGB PNG (R the map, G the line weight halved)
    packed in the .blend, tagged with the code it was made for; replaces the face's previous one."""
    name, size = f"SEMM identity {ob.name}", detail.shape[0]
    if ob.semm.identity_image is not None:  # only this rig uses it: replaced, not piled up in the .blend
        release_image(ob, ob.semm.identity_image, held=1)
    image = packed_image(name, identity_png(detail, weight), size, ".png")  # PNG row 0 is the image's top
    image["semm_code"] = digest.hex()
    for mat in face_materials(ob):
        set_images(mat.node_tree.nodes, "Identity", image)
        fields = mat.node_tree.nodes.get(MATERIAL_NODE_PREFIX + "Detail")
        if fields is not None:  # above 256 the fields are read B-spline cubic, as `compose` upsamples them
            fields.interpolation = "Linear" if size == MAP_SIZE else "Cubic"
    return image
