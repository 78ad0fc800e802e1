"""Blender data the rig reads and owns, and the one error it raises: paths, ownership, images, arrays.

General helpers over bpy with no knowledge of the model: where a path setting points, whether a face may be
changed (linked, shared), its own id, packed images, pixels and mesh arrays read in one `foreach_get`.
"""

from __future__ import annotations

import uuid

import bpy
import numpy as np

from semm_model.maps.detail_maps import MAP_SIZE
from semm_model.errors import SEMMError


UV_LAYER = "SEMM"  # the face's UV layer in the canonical frame, which the rig reads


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


def is_rig(ob) -> bool:
    """Whether `ob` is a mesh set up as a wrinkle rig (what the rig operators' polls and the handler ask)."""
    return ob is not None and ob.type == "MESH" and ob.semm.is_rig


def face_materials(ob) -> set:
    """The face's materials that have a node tree (each once, empty slots left out)."""
    return {m for m in ob.data.materials if m is not None and m.node_tree is not None}


def release_image(ob, image, held: int = 0) -> None:
    """Remove `image` when only the face uses it (its materials' nodes, its fake user, `held` pointers of the
    face's): never data another object still shows."""
    ours = held + image.use_fake_user + sum(1 for m in face_materials(ob) for n in m.node_tree.nodes
                                            if getattr(n, "image", None) == image)
    if image.users <= ours:
        bpy.data.images.remove(image)


def key_path(name: str) -> str:
    """A shape key's data path from its Key, quoted (a name may hold `"` or `\\`)."""
    return f'key_blocks["{bpy.utils.escape_identifier(name)}"]'


def channelbag(ob):
    """The F-curves of the object's action in its own slot (Blender 5 keeps them per slot), or None."""
    from bpy_extras import anim_utils
    ad = ob.animation_data
    return anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot) if ad and ad.action else None


def scripted_driver(owner, path: str, expression: str, variables, index: int = -1) -> None:
    """A simple-expression driver on `owner`'s `path` (`index` of an array), over `variables`: (name, ID type,
    ID, data path) each, read as single properties."""
    drv = owner.driver_add(path, index).driver
    drv.type = "SCRIPTED"
    for name, id_type, target, data_path in variables:
        v = drv.variables.new()
        v.name, v.type = name, "SINGLE_PROP"
        v.targets[0].id_type, v.targets[0].id, v.targets[0].data_path = id_type, target, data_path
    drv.expression = expression


def read_array(collection, attr: str, dtype, width: int) -> np.ndarray:
    """`collection.foreach_get(attr)` as a (len, width) array."""
    out = np.empty(len(collection) * width, dtype)
    collection.foreach_get(attr, out)
    return out.reshape(-1, width)


def image_pixels(image: bpy.types.Image) -> np.ndarray:
    """An image's pixels as (H, W, 4) float32, row 0 at the top of the frame."""
    w, h = image.size
    out = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(out)
    return out.reshape(h, w, 4)[::-1]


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
