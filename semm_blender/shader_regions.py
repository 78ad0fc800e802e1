"""The shader rig's region weights: `object.semm.regions` in nodes and drivers, as `RegionStrengths` shapes the
live change, building only what the weights need (`level`).

With strengths alone (no curve) the expression's gain and the age's are one map, G = o (1 + sum_r mask_r
(s_r - 1)), on the shader rig's sum. With a curve they differ: fields' = G (x) F + H (x) years A, F the shader
rig's sum over the channels alone (and the basis' mean), A the basis' field per year of age, G = o (1 + sum_r
mask_r (g_r - 1)), H the strengths' map, the masks three a texture (RGB). The age is kept apart from F, not
taken out of it: a curve below 1 makes g_r large where a region is at rest, which would magnify F's rounding
(a basis with a mean, fitted to networks without a change model, has no region drive: there G = H).
Each region's weight is one simple driver (a curve's activation a max over the object's `ACTIVATION`
entries, each driven from the shape keys as the channels' drivers read them) over custom properties
`PROPERTY` names (a Blender without SEMM cannot read `semm.regions`), which take the panel's values and keys.
"""

from __future__ import annotations

import numpy as np

from semm_model.face_basis import FaceBasis
from semm_model.region_strengths import ACTIVATION_FLOOR, REGIONS
from semm_model.vocabulary import AGE_LIMITS

from .blender_data import channelbag, face_materials, key_path, scripted_driver
from .frame_uv import Nodes
from .material import MATERIAL_NODE_PREFIX
from .rig_settings import region_strengths

NODE = MATERIAL_NODE_PREFIX + "Shader regions "  # its nodes' names (the shader rig's prefix: removed with it)
PROPERTY = "semm_region_{}"  # the object's custom properties the drivers read: overall, then <region>_strength|curve
MASKS_PER_TEXTURE = 3  # R, G, B: a Vector Math dot product takes three
LEVELS = ("NONE", "STRENGTHS", "CURVES")  # `level`: what the nodes weight
ACTIVATION = "semm_region_activation"  # the object's float array of driven partial activations (max of a few
#   channels each), which the region drivers read: one driver's expression could not hold all 51 channels
EXPRESSION_CHARS = 255  # a driver's expression holds 255 characters (DNA's char expression[256])


def property_names() -> dict[str, str]:
    """`semm.regions`' data paths (from the object) -> the custom property each is copied to."""
    out = {"semm.regions.strength": PROPERTY.format("overall")}
    for name in REGIONS:
        for what in ("strength", "curve"):
            out[f"semm.regions.{name}.{what}"] = PROPERTY.format(f"{name}_{what}")
    return out


def copy_settings(ob) -> None:
    """Set the custom properties from the rig's region weights (clamped as the live rig clamps them)."""
    r = region_strengths(ob)
    ob[PROPERTY.format("overall")] = r.strength
    for name in REGIONS:
        ob[PROPERTY.format(f"{name}_strength")] = r.strengths[name]
        ob[PROPERTY.format(f"{name}_curve")] = r.curves[name]
    ob.update_tag()


def age_part(basis: FaceBasis) -> tuple[np.ndarray, float]:
    """The basis' field per year of age (3, 256, 256), scaled to a largest value of 1 for half floats, and that
    scale."""
    rest = basis.fields()
    step = 1.0 if basis.age + 1.0 <= AGE_LIMITS[1] else -1.0
    per_year = (basis.fields(None, basis.age + step) - rest) / np.float32(step)
    scale = float(np.abs(per_year).max()) or 1.0
    return (per_year / np.float32(scale)).astype(np.float32), scale


def textures(per_year: np.ndarray | None, masks: np.ndarray) -> list[np.ndarray]:
    """The RGBA float16 (256, 256, 4) images the nodes read: the age field where it is summed apart (with a
    curve), then the masks three a texture."""
    planes = list(masks) + [np.zeros_like(masks[0])] * (-len(masks) % MASKS_PER_TEXTURE)
    rgb = ([] if per_year is None else [per_year]) + [np.stack(planes[i:i + 3]) for i in range(0, len(planes), 3)]
    zero = np.zeros((1, *masks.shape[1:]), np.float32)
    return [np.concatenate([t, zero]).transpose(1, 2, 0).astype(np.float16) for t in rgb]


def level(ob) -> str:
    """What the face's region weights need in nodes (LEVELS): nothing while all are 1 and unkeyed; gain maps
    while only strengths differ or are keyed; the activations' drivers once a curve does (they cost the most
    per frame)."""
    r, bag = region_strengths(ob), channelbag(ob)
    keyed = {fc.data_path for fc in bag.fcurves} if bag is not None else set()
    if any(v != 1.0 for v in r.curves.values()) or any(p.startswith("semm.regions.") and p.endswith(".curve")
                                                        for p in keyed):
        return "CURVES"
    if not r.is_default or any(p.startswith("semm.regions.") for p in keyed):
        return "STRENGTHS"
    return "NONE"


def built_level(ob) -> str:
    """What the face's shader rig weights (LEVELS), read from its nodes."""
    nodes = [n.name for m in face_materials(ob) for n in m.node_tree.nodes]
    return ("CURVES" if NODE + "expression overall" in nodes else "STRENGTHS" if NODE + "strength overall" in nodes
            else "NONE")


def apply_settings(ob) -> str:
    """Give a shader rig the panel's region weights (`copy_settings`); '' or the sentence saying the rig must
    be made again because they now need more nodes than it has."""
    copy_settings(ob)
    if LEVELS.index(level(ob)) <= LEVELS.index(built_level(ob)):
        return ""
    return (f"{ob.name}'s shader rig was made without these region weights; press Use Shader Rig again to "
            "apply them")


def gain_expressions(channels: list[tuple[int, float, list[str]]], drive: np.ndarray | None
                     ) -> tuple[list[tuple[str, list[int]]], list[tuple[str, list[str]]], list[str]]:
    """The region drivers' expressions: per region (the expression of o (g_r - 1), the `ACTIVATION` entries it
    reads as a0, a1, ..), each `ACTIVATION` entry's (expression, the shape keys it reads as k0, k1, ..), and per
    region the expression of o (s_r - 1); o, s, p are the overall strength and the region's strength and curve.
    g_r = s max(a_r, floor) ** (p - 1), a_r = min(max(0, d_c e_c ..), 1) over the channels c that drive the
    region at least the floor (`ChangeModel.region_drive`; none: a_r = 1), e_c = clamp(factor (k0 + ..), 0, 1)
    as each channel's own driver (`shader_rig.channel_expressions`); a driver's expression holds at most
    EXPRESSION_CHARS, so a_r is a max over entries of a few."""
    gains, entries = [], []
    for r in range(len(REGIONS)):
        if drive is None:
            gains.append(("o*(s-1)", []))
            continue
        terms = [(float(drive[c, r]), factor, names) for c, factor, names in channels
                 if drive[c, r] >= ACTIVATION_FLOOR]  # below the floor a term never lifts a_r past it
        mine = []
        while terms:
            text, keys = "", []
            while terms and (not text or len(text) + len(_term(*terms[0], len(keys))) + 8 <= EXPRESSION_CHARS):
                text += "," + _term(*terms[0], len(keys))
                keys += terms.pop(0)[2]
            mine.append(len(entries))
            entries.append((f"max(0{text})", keys))
        act = "max(0," + ",".join(f"a{j}" for j in range(len(mine))) + ")" if mine else "0"
        gains.append((f"o*(s*pow(max(min({act},1),{ACTIVATION_FLOOR!r}),p-1)-1)", mine))
    return gains, entries, ["o*(s-1)"] * len(REGIONS)


def weight_expression(factor: float, names: list[str]) -> str:
    """A channel's weight as a simple driver expression over its keys' variables `names`: clamp(factor (k0 +
    k1 ..), 0, 1), `expression_from_keys` in driver form."""
    return f"clamp({factor!r}*({'+'.join(names)}),0,1)"


def _term(drive: float, factor: float, names: list[str], first: int) -> str:
    """One channel's d_c e_c in an activation entry, its keys numbered from `first`."""
    return f"{drive:.6g}*" + weight_expression(factor, [f"k{first + j}" for j in range(len(names))])


def remove(ob) -> None:
    """Remove the activation drivers and entries from the object (the shader rig's nodes go with its own)."""
    ad = ob.animation_data
    if ad is not None:
        for fc in [fc for fc in ad.drivers if fc.data_path == f'["{ACTIVATION}"]']:
            ad.drivers.remove(fc)
    if ACTIVATION in ob:
        del ob[ACTIVATION]


def drive_activations(ob, channels: list[tuple[int, float, list[str]]], drive: np.ndarray | None
                      ) -> tuple[list[tuple[str, list[int]]], list[str]]:
    """The object's `ACTIVATION` entries, made again and driven from the shape keys (`gain_expressions`), once
    for all the face's materials; returns the gains' expressions `build` takes for CURVES."""
    expression_gains, entries, age_gains = gain_expressions(channels, drive)
    remove(ob)
    if entries:
        ob[ACTIVATION] = [0.0] * len(entries)
        for i, (expression, keys) in enumerate(entries):
            scripted_driver(ob, f'["{ACTIVATION}"]', expression, [
                (f"k{j}", "KEY", ob.data.shape_keys, key_path(key) + ".value") for j, key in enumerate(keys)], i)
    return expression_gains, age_gains


def build(ob, nt, fields, uv, images, cubic: bool, gains, age_property: str, age_reference: float,
          age_scale: float, needs: str) -> object:
    """The nodes in `nt` that weight `fields` (the shader rig's sum: S, P, D) by region as `needs` (LEVELS other
    than NONE) asks, STRENGTHS by one gain map, CURVES by G on `fields` (then the channels' alone) plus H on
    the age's part, which they add; returns the socket of the result. `images`: `textures` as images; `gains`:
    `drive_activations`' expressions (CURVES only)."""
    n = Nodes(nt, NODE)

    def own(name):
        return [("o", "OBJECT", ob, f'["{PROPERTY.format("overall")}"]')] + ([] if name is None else [
            ("s", "OBJECT", ob, f'["{PROPERTY.format(name + "_strength")}"]'),
            ("p", "OBJECT", ob, f'["{PROPERTY.format(name + "_curve")}"]')])

    first_mask = 1 if needs == "CURVES" else 0  # the age field comes first where it is summed apart

    def gain(which, expressions, reads, row):
        """o (1 + sum_r mask_r w_r) from driven weights w_r (`expressions`, reading `ACTIVATION` at `reads`)."""
        overall = n.new("ShaderNodeValue", f"{which} overall", (-1500, row))
        scripted_driver(overall.outputs[0], "default_value", "o", own(None))
        total = overall.outputs[0]
        for t in range(len(texels) - first_mask):
            at = row - 100 - 60 * t
            weights = n.new("ShaderNodeCombineXYZ", f"{which} weights {t}", (-1500, at))
            dot = n.new("ShaderNodeVectorMath", f"{which} dot {t}", (-1350, at), operation="DOT_PRODUCT")
            n.set(dot.inputs[0], texels[first_mask + t])
            n.set(dot.inputs[1], weights.outputs[0])
            total = n.math(f"{which} sum {t}", "ADD", total, dot.outputs["Value"], at=(-1200, at))
            for c, r in enumerate(range(MASKS_PER_TEXTURE * t, min(MASKS_PER_TEXTURE * (t + 1), len(REGIONS)))):
                scripted_driver(weights.inputs[c], "default_value", expressions[r], own(REGIONS[r]) + [
                    (f"a{j}", "OBJECT", ob, f'["{ACTIVATION}"][{i}]') for j, i in enumerate(reads[r])])
        return total

    def scaled(label, vector, scale, at):
        node = n.new("ShaderNodeVectorMath", label, at, operation="SCALE")
        n.set(node.inputs[0], vector)
        n.set(node.inputs["Scale"], scale)
        return node.outputs[0]

    texels = []
    for i, image in enumerate(images):
        tex = n.new("ShaderNodeTexImage", f"texture {i}", (-1700, -900 - 220 * i), image=image,
                    interpolation="Cubic" if cubic else "Linear", extension="EXTEND")
        n.set(tex.inputs["Vector"], uv)
        texels.append(tex.outputs["Color"])
    if needs == "STRENGTHS":  # no curve: one gain map for both parts (G = H) on the shader rig's sum
        return scaled("weighted fields", fields, gain("strength", ["o*(s-1)"] * len(REGIONS), [[]] * len(REGIONS),
                                                      -800), (-900, -700))
    expression_gains, age_gains = gains
    years = n.new("ShaderNodeValue", "years", (-1500, -700))
    scripted_driver(years.outputs[0], "default_value", f"(age-{age_reference!r})*{age_scale!r}",
                    [("age", "OBJECT", ob, f'["{age_property}"]')])
    g = gain("expression", [e for e, _ in expression_gains], [r for _, r in expression_gains], -800)
    h = gain("age", age_gains, [[]] * len(REGIONS), -1300)
    ageing = scaled("ageing weighted", scaled("ageing", texels[0], years.outputs[0], (-1200, -1800)), h,
                    (-1050, -1700))
    return n.vector_math("weighted fields", "MULTIPLY_ADD", fields, g, ageing, at=(-900, -700))
