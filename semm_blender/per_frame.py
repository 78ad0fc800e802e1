"""Per frame: the rig's shape keys (or its mesh's strain) and age -> the change's three fields -> the fields
image the material reads.

What the frame handler runs (`write`), cached per rounded inputs (`session.FIELD_CACHE`), and the detail map
the material composes from it (`current_map`), which a bake writes.
"""

from __future__ import annotations

import bpy
import numpy as np

from semm_model.face.channel_mapping import expression_from_keys
from semm_model.maps.detail_maps import MAP_SIZE
from semm_model.maps.field_cache import cache_key

from . import deformation
from .blender_data import RigError
from .identity_store import code_digest, detailed_code, stored_code
from .material import check_images
from .rig_settings import mapping, region_strengths, setting, shape_key_values
from .session import FIELD_CACHE, model


def frame_inputs(ob: bpy.types.Object, depsgraph=None) -> tuple[tuple, np.ndarray]:
    """What the current frame's map depends on besides the model: (a hashable key of the identity code's
    digest, the rounded expression and age, and the region weights where they are not all 1; the expression
    itself). The expression comes from the shape keys, or with `object.semm.source` 'DEFORMATION' from the
    evaluated mesh's strain (`deformation.expression`) in `depsgraph` (the frame handler's: a render's own;
    None: the view layer's)."""
    if ob.semm.source == "DEFORMATION":
        expression = deformation.expression(ob, depsgraph)
    else:
        expression = expression_from_keys(mapping(ob), shape_key_values(ob))
    key = cache_key(code_digest(ob), expression, setting(ob, "age"), setting(ob, "features"))
    regions = region_strengths(ob)
    return (key if regions.is_default else key + (regions.key(),)), expression


def current_fields(ob: bpy.types.Object, inputs: tuple[tuple, np.ndarray] | None = None) -> np.ndarray:
    """The change's three fields (3, 256, 256) for the object's current shape keys and age (`DetailModel.fields`);
    a view of the cached pixels. `inputs`: `frame_inputs(ob)` when the caller has them already."""
    return _field_pixels(ob, inputs).reshape(MAP_SIZE, MAP_SIZE, 4)[::-1, :, :3].transpose(2, 0, 1)


def _field_pixels(ob: bpy.types.Object, inputs: tuple[tuple, np.ndarray] | None = None) -> np.ndarray:
    """The current fields as the fields image's flat RGBA pixels (Blender's rows, bottom first), cached: a
    frame the cache has costs one `foreach_set`."""
    key, expression = frame_inputs(ob) if inputs is None else inputs
    m = model()
    return FIELD_CACHE.get(key, lambda: field_pixels(m.fields(stored_code(ob, key[0]), expression=expression,
                                                              age=setting(ob, "age"), features=key[3],
                                                              regions=region_strengths(ob))))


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
    code = detailed_code(ob, key[0][0])
    return compose(current_fields(ob, key), code.detail, code.detail_line_weight)


def write_fields(image: bpy.types.Image, pixels: np.ndarray) -> None:
    """The fields' RGBA pixels (`field_pixels`) in one `foreach_set`."""
    if tuple(image.size) != (MAP_SIZE, MAP_SIZE):
        raise RigError(f"detail image {image.name} is {image.size[0]} x {image.size[1]}; it must be 256 x 256 "
                       "(run Setup Rig again to recreate it)")
    image.pixels.foreach_set(pixels)
    image.update()


def write(ob: bpy.types.Object, depsgraph=None) -> None:
    """Compute (or fetch from the cache) and write the object's change fields for its current frame. Shader
    image nodes read the new pixels without any depsgraph tag (only a Displace modifier would need `ob.update_tag()`), so none is sent."""
    if ob.semm.image is None:
        raise RigError(f"{ob.name}'s detail image was deleted; run Setup Wrinkle Rig again to recreate it")
    if not ob.semm.live:  # a baked rig's files (a live rig's images are packed or generated: per frame, no check)
        check_images(ob)
    write_fields(ob.semm.image, _field_pixels(ob, frame_inputs(ob, depsgraph)))
