"""Helpers the tests of every folder import by name: the team's shared data, a small seeded model, test faces
in Blender and the map their material shows."""

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


def shared(*parts: str) -> Path:
    """A path under ../shared/data; skips the test with the reason when it is not there."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} not found: these tests read the team's shared data (../shared/data), "
                    "which a fresh clone does not have")
    return path


def small_model(seed: int = 2):
    """A seeded tiny model whose noise inputs are switched on, so its maps visibly vary with the inputs."""
    from semm_model import DetailModel
    model = DetailModel.random("tiny", seed=seed)
    for layer in model.net.G.noise_layers():
        layer.weight.data.fill_(0.3)
    return model


def shown_map(ob):
    """The map the material shows now, composed in numpy from its two images as its nodes compose them."""
    from semm_blender.blender_data import RigError, image_pixels
    from semm_model.change_model import compose
    from semm_model.maps.detail_maps import LINE_WEIGHT_SCALE, from_png16
    s = ob.semm
    if s.identity_image is None or s.image is None:
        raise RigError(f"{ob.name}'s detail images were deleted; run Setup Wrinkle Rig again to recreate them")
    own = image_pixels(s.identity_image)
    fields = np.ascontiguousarray(image_pixels(s.image)[..., :3].transpose(2, 0, 1))
    return compose(fields, from_png16(own[..., 0]), from_png16(own[..., 1]) * LINE_WEIGHT_SCALE)


def detail_pixels(ob):
    """The map the rig's material shows (`shown_map`, from its images) at 256 x 256, model units, row 0 at
    the top of the canonical frame."""
    from semm_model.maps.detail_maps import downsample
    return downsample(shown_map(ob))


def shown_fields(ob, mat=None):
    """The fields (3, 256, 256) the shader rig's nodes compute now, evaluated in numpy from its node graph
    (the nodes it builds, Value nodes as their drivers left them, textures from their images' pixels)."""
    from semm_blender.blender_data import RigError, image_pixels
    from semm_blender.shader_rig import FIELDS_NODE
    from semm_model.maps.detail_maps import MAP_SIZE
    nt = (mat or ob.data.materials[0]).node_tree

    def texels(tex):  # a texture node's image, or the tile of an atlas its coordinates are moved to
        pixels, move = image_pixels(tex.image), tex.inputs["Vector"].links[0].from_node
        if " tile " not in move.name:
            return pixels
        side, offset = pixels.shape[0], move.inputs[2].default_value
        x, y = round(offset[0] * side), round(side - MAP_SIZE - offset[1] * side)
        return pixels[y:y + MAP_SIZE, x:x + MAP_SIZE]

    def value(socket):
        if not socket.is_linked:
            v = socket.default_value
            return np.float32(v) if isinstance(v, float) else np.array(v, np.float32)[:, None, None]
        link = socket.links[0]
        n, out = link.from_node, list(link.from_node.outputs).index(link.from_socket)
        if n.type == "VALUE":
            return np.float32(n.outputs[0].default_value)
        if n.type == "TEX_IMAGE":  # its Color (RGB) or its Alpha
            pixels = texels(n)
            return pixels[..., :3].transpose(2, 0, 1) if out == 0 else pixels[..., 3]
        if n.type == "SEPARATE_COLOR":
            return texels(n.inputs[0].links[0].from_node)[..., out]
        if n.type == "SEPXYZ":
            return value(n.inputs[0])[out]
        if n.type == "COMBXYZ":
            xyz = np.stack(np.broadcast_arrays(*(np.asarray(value(s)) for s in n.inputs[:3])))
            return xyz.reshape(3, 1, 1) if xyz.ndim == 1 else xyz
        if n.type in ("VECT_MATH", "MATH") and n.operation == "MULTIPLY_ADD":
            return value(n.inputs[0]) * value(n.inputs[1]) + value(n.inputs[2])
        if n.type == "VECT_MATH" and n.operation == "MULTIPLY":
            return value(n.inputs[0]) * value(n.inputs[1])
        if n.type == "VECT_MATH" and n.operation == "DOT_PRODUCT":
            return (value(n.inputs[0]) * value(n.inputs[1])).sum(0)
        if n.type == "VECT_MATH" and n.operation == "SCALE":
            return value(n.inputs[0]) * value(n.inputs["Scale"])
        if n.type == "MATH" and n.operation in ("ADD", "SUBTRACT"):
            a, b = value(n.inputs[0]), value(n.inputs[1])
            return a + b if n.operation == "ADD" else a - b
        raise RigError(f"the shader rig has a node it does not build: {n.name}")

    return np.broadcast_to(value(nt.nodes[FIELDS_NODE].inputs[0]), (3, MAP_SIZE, MAP_SIZE)).astype(np.float32)


def model_loaded() -> bool:
    """Whether a model is in memory this session (a baked sequence plays without one)."""
    from semm_blender import session
    return session._model is not None


def make_face(name="Face", uv="SEMM", keys=("browInnerUp", "mouthSmile_L", "mouthSmile_R", "jawOpen")):
    """A 0.2 m grid whose UVs stand in for a SEMM layer, with a Basis and the given shape keys at 0."""
    import bpy
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=32, y_subdivisions=32, size=0.2, calc_uvs=uv is not None)
    ob = bpy.context.active_object
    ob.name = name
    if uv:
        ob.data.uv_layers[0].name = uv
    if keys:
        ob.shape_key_add(name="Basis")
        for k in keys:
            ob.shape_key_add(name=k).value = 0.0
    return ob


def linked_face(tmp_path, name: str = "Face"):
    """The scene's face saved as a library, a new empty scene, and the face linked back from it (read-only data,
    as a studio's character file), active."""
    import bpy
    library = tmp_path / "character.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(library))
    bpy.ops.wm.read_homefile(use_empty=True)
    with bpy.data.libraries.load(str(library), link=True) as (_, dst):
        dst.objects = [name]
    linked = dst.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    bpy.context.view_layer.objects.active = linked
    return linked
