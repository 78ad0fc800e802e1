"""The rig's material above the canonical frame: a head's forehead past v = 1 shows the frame's forehead band
continued (`semm_model.maps.continuation`), as Cycles bakes it into the mesh's own layout."""

import numpy as np
import pytest

from helpers import make_face
from semm_model.maps.detail_maps import LINE_WEIGHT_SCALE, from_png16
from semm_model.maps import continuation as C

bpy = pytest.importorskip("bpy")
from semm_blender import material  # noqa: E402
from semm_blender.blender_data import image_pixels  # noqa: E402

pytestmark = pytest.mark.usefixtures("blender", "empty_scene")


def bake_what(nt, height, socket) -> None:
    """Make the material's height node (a multiply-add) pass `socket` alone: socket * 1 + 0."""
    for i, value in ((1, 1.0), (2, 0.0)):
        for link in list(height.inputs[i].links):
            nt.links.remove(link)
        height.inputs[i].default_value = value
    nt.links.new(socket, height.inputs[0])


def test_the_material_continues_the_forehead_above_the_frame(tmp_path):
    import OpenEXR
    from semm_blender.bake_uv import bake_to_uv, uv_bake_path

    ob = make_face()
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    ob.semm.detail_size = "256"  # the map the material reads is the one compared with, pixel for pixel
    own = image_pixels(ob.semm.identity_image)  # the material's images: the face's map and line weight,
    detail, weight = from_png16(own[..., 0]), from_png16(own[..., 1]) * LINE_WEIGHT_SCALE
    fields = np.ascontiguousarray(image_pixels(ob.semm.image)[..., :3].transpose(2, 0, 1))  # and the change
    me = ob.data
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers["SEMM"].uv.foreach_get("vector", uv)
    me.uv_layers.new(name="Own").uv.foreach_set("vector", uv)
    uv = uv.reshape(-1, 2)
    uv[:, 1] = 0.6 + 0.6 * uv[:, 1]  # the SEMM layout now reaches from row 102 to 51 rows above the frame
    me.uv_layers["SEMM"].uv.foreach_set("vector", uv.ravel())
    me.uv_layers.active = me.uv_layers["SEMM"]
    nt = me.materials[0].node_tree
    height = nt.nodes[material.HEIGHT_NODE]  # what the bake reads: here the frame alone, then the fade alone
    bake_what(nt, height, nt.nodes[material.FRAME_NODE].outputs["Result"])
    bake_to_uv(ob, "Own", str(tmp_path), [1], size=512, margin=2)  # a texel under half a frame pixel
    with OpenEXR.File(str(uv_bake_path(tmp_path, ob.name, "Own", 1))) as f:
        baked = f.channels()["Y"].pixels  # row 0 at own v = 1
    own = (np.arange(512) + 0.5) / 512
    u, v = np.meshgrid(own, 0.6 + 0.6 * (1 - own))
    want = C.frame_at(detail, u, v, fields, weight)
    rows = (1 - v) * 256
    above = (rows < 0) & (rows > -48) & (np.abs(u - 0.5) < 0.3)
    assert want[above].std() > 0.3 * detail[16:36, 50:206].std()  # there is detail up there to show
    inside = (rows > C.BAND[1] + 2) & (rows < 100) & (np.abs(u - 0.5) < 0.3)  # the frame itself, as baked
    corr = lambda m: np.corrcoef(baked[m], want[m])[0, 1]  # noqa: E731
    assert corr(inside) > 0.99 and corr(above) > 0.99  # the nodes compose what the library does
    bake_what(nt, height, nt.nodes["SEMM Detail weight"].outputs[0])  # and the detail's weight is the library's fade
    bake_to_uv(ob, "Own", str(tmp_path), [1], size=512, margin=2)
    with OpenEXR.File(str(uv_bake_path(tmp_path, ob.name, "Own", 1))) as f:
        weight = f.channels()["Y"].pixels
    assert np.abs(weight - C.fade(u, v))[2:-2, 2:-2].max() < 2e-3  # (the bake's margin aside)
    assert weight[(rows < -10) & (np.abs(u - C.SIDES[0]) > C.SIDES[2])].max() < 2e-3  # none at the temples


def test_beyond_the_detail_the_head_has_skin(tmp_path):
    import OpenEXR
    from semm_blender.bake_uv import bake_to_uv, uv_bake_path
    from semm_model.maps.skin_micro import skin_tile

    ob = make_face()
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    me = ob.data
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers["SEMM"].uv.foreach_get("vector", uv)
    me.uv_layers.new(name="Own").uv.foreach_set("vector", uv)
    me.uv_layers["SEMM"].uv.foreach_set("vector", uv + 2.0)  # the whole mesh far from the face: scalp, neck
    me.uv_layers.active = me.uv_layers["SEMM"]
    bake_to_uv(ob, "Own", str(tmp_path), [1], size=256, margin=2)
    with OpenEXR.File(str(uv_bake_path(tmp_path, ob.name, "Own", 1))) as f:
        baked = f.channels()["Y"].pixels
    tile = skin_tile(ob.semm.identity_age)
    assert 0.5 * tile.std() < baked.std() < 1.5 * tile.std()  # pores and furrows, as deep as the tile's
    assert abs(baked.mean()) < 0.2 * tile.std()
