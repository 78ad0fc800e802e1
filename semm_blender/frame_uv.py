"""The material's frame coordinates in nodes: the `SEMM` UV continued above the canonical frame, and the fade
that ends the detail (`semm_model.maps.continuation`, whose numpy functions these nodes transcribe one to one).

`frame_uvs` gives three UV sockets: the two copies the face's own images are read at (A, B, with A's weight)
and the continuous one the change's smooth fields are read at; `blend` mixes two copies of an image's value
as `continuation.blend`; `fade` is the detail's weight: the frame's edge fade at the sides and the chin,
the continuation's staggered fade above the forehead.
"""

from __future__ import annotations

import math

from semm_model.maps import continuation as C

class Nodes:
    """Makes labelled nodes in one node tree (`prefix` + label), linking sockets and setting plain values."""

    def __init__(self, nt, prefix: str):
        self.nt, self.prefix = nt, prefix

    def new(self, kind: str, label: str, at=(0, 0), **props):
        node = self.nt.nodes.new(kind)
        node.name = node.label = self.prefix + label
        node.location = at
        for key, value in props.items():
            setattr(node, key, value)
        return node

    def math(self, label: str, operation: str, *inputs, at=(0, 0)):
        node = self.new("ShaderNodeMath", label, at, operation=operation)
        for socket, value in zip(node.inputs, inputs):
            self.set(socket, value)
        return node.outputs[0]

    def vector_math(self, label: str, operation: str, *inputs, at=(0, 0)):
        """A Vector Math node's first output, its inputs sockets, vectors (tuples) or None (left as they are)."""
        node = self.new("ShaderNodeVectorMath", label, at, operation=operation)
        for socket, value in zip(node.inputs, inputs):
            self.set(socket, value)
        return node.outputs[0]

    def set(self, socket, value) -> None:
        """`value` into `socket`: a number or a vector (tuple) as its default, a socket linked to it."""
        if isinstance(value, (int, float)):
            socket.default_value = float(value)
        elif isinstance(value, tuple):
            socket.default_value = value
        elif value is not None:
            self.nt.links.new(value, socket)


def frame_uvs(n: Nodes, uv, at=(-1700, -300)):
    """(uv A, uv B, weight of A, fields uv) sockets for the `SEMM` UV socket `uv` (`continuation.copies` and
    `continuation.frame_v`)."""
    x, y = at
    split = n.new("ShaderNodeSeparateXYZ", "Frame position", (x, y))
    n.nt.links.new(uv, split.inputs[0])
    u, v = split.outputs["X"], split.outputs["Y"]
    start, end = C.BAND
    height = end - start
    row = n.math("Frame row", "MULTIPLY_ADD", v, -C.SIZE, C.SIZE, at=(x + 150, y))
    t = n.math("Band phase", "MULTIPLY_ADD", row, 1 / height, -start / height, at=(x + 300, y))
    inside = n.math("Below band middle", "GREATER_THAN", row, start + height / 2, at=(x + 300, y - 60))
    outside = n.math("Above band middle", "SUBTRACT", 1.0, inside, at=(x + 450, y - 60))

    def copy(name: str, phase: float, odd: float, dy: int):
        shifted = n.math(f"{name} phase", "ADD", t, phase, at=(x + 450, y + dy))
        frac = n.math(f"{name} in band", "FRACT", shifted, at=(x + 600, y + dy))
        band = n.math(f"{name} band", "FLOOR", shifted, at=(x + 600, y + dy - 40))
        source = n.math(f"{name} row", "MULTIPLY_ADD", frac, height, start, at=(x + 750, y + dy))
        which = n.math(f"{name} side", "FLOORED_MODULO", n.math(f"{name} band+", "ADD", band, odd,
                                                                  at=(x + 750, y + dy - 40)), 2.0,
                       at=(x + 900, y + dy - 40))
        return frac, source, n.math(f"{name} shift", "MULTIPLY", which, C.SHIFT, at=(x + 1050, y + dy - 40))

    frac_a, row_a, shift_a = copy("A", 0.0, 0.0, 200)
    _, row_b, shift_b = copy("B", 0.5, 1.0, 100)
    mixed = n.new("ShaderNodeMix", "A row", (x + 900, y + 200), data_type="FLOAT")
    n.set(mixed.inputs["Factor"], inside)
    n.set(mixed.inputs["A"], row_a)
    n.set(mixed.inputs["B"], row)
    row_a = mixed.outputs["Result"]
    shift_a = n.math("A shift above", "MULTIPLY", shift_a, outside, at=(x + 1200, y + 160))
    tri = n.math("A weight edge", "ABSOLUTE", n.math("A centred", "MULTIPLY_ADD", frac_a, 2.0, -1.0,
                                                     at=(x + 750, y + 260)), at=(x + 900, y + 260))
    weight = n.math("A weight", "MAXIMUM", n.math("A weight band", "SUBTRACT", 1.0, tri, at=(x + 1050, y + 260)),
                    inside, at=(x + 1200, y + 260))

    def combine(label: str, u_socket, v_socket, dy: int):
        node = n.new("ShaderNodeCombineXYZ", label, (x + 1400, y + dy))
        n.set(node.inputs["X"], u_socket)
        n.set(node.inputs["Y"], v_socket)
        return node.outputs[0]

    v_of = lambda label, r, dy: n.math(label, "MULTIPLY_ADD", r, -1 / C.SIZE, 1.0, at=(x + 1250, y + dy))  # noqa: E731
    uv_a = combine("UV A", n.math("A u", "ADD", u, shift_a, at=(x + 1250, y + 120)), v_of("A v", row_a, 200), 200)
    uv_b = combine("UV B", n.math("B u", "ADD", u, shift_b, at=(x + 1250, y + 20)), v_of("B v", row_b, 100), 100)
    bottom = 1.0 - end / C.SIZE  # frame_v: the band mirrored back and forth above its lower edge
    above = n.math("Above band", "SUBTRACT", v, bottom, at=(x + 150, y - 150))
    folded = n.math("Band folded", "PINGPONG", n.math("Above band+", "MAXIMUM", above, 0.0, at=(x + 300, y - 150)),
                    height / C.SIZE, at=(x + 450, y - 150))
    below = n.math("Below band", "MINIMUM", above, 0.0, at=(x + 450, y - 200))
    fields_v = n.math("Fields v", "ADD", n.math("Fields v-", "ADD", folded, below, at=(x + 600, y - 150)), bottom,
                      at=(x + 750, y - 150))
    uv_fields = combine(FIELDS_UV_LABEL, u, fields_v, -150)
    return uv_a, uv_b, weight, uv_fields


FIELDS_UV_LABEL = "Fields UV"  # the continuous coordinates the change's fields are read at (the shader rig's too)


def blend(n: Nodes, label: str, a, b, weight, at=(0, 0)):
    """`continuation.blend` of two value sockets: (w a + (1 - w) b) / sqrt(w^2 + (1 - w)^2)."""
    x, y = at
    other = n.math(f"{label} 1-w", "SUBTRACT", 1.0, weight, at=(x, y - 60))
    mixed = n.math(f"{label} mixed", "MULTIPLY_ADD", a, weight, n.math(f"{label} b", "MULTIPLY", b, other,
                                                                       at=(x, y - 120)), at=(x + 150, y))
    norm = n.math(f"{label} norm", "SQRT", n.math(f"{label} w2", "MULTIPLY_ADD", weight, weight,
                                                  n.math(f"{label} 1-w2", "MULTIPLY", other, other, at=(x, y - 180)),
                                                  at=(x + 150, y - 120)), at=(x + 300, y - 120))
    return n.math(f"{label} kept", "DIVIDE", mixed, norm, at=(x + 450, y))


def fade(n: Nodes, uv, at=(-700, -650)):
    """The detail's weight 0..1 at the `SEMM` UV socket `uv`, `continuation.fade`: a smoothstep over the
    frame's outer EDGE_FADE_PX at the sides and below the chin, times the forehead's staggered fade above."""
    x, y = at
    split = n.new("ShaderNodeSeparateXYZ", "Fade position", (x, y))
    n.nt.links.new(uv, split.inputs[0])
    u, v = split.outputs["X"], split.outputs["Y"]
    edge = n.math("From side or chin", "MINIMUM", n.math("From sides", "MINIMUM", u,
                                                         n.math("From right", "SUBTRACT", 1.0, u, at=(x + 150, y)),
                                                         at=(x + 300, y)), v, at=(x + 450, y))
    sides = n.new("ShaderNodeMapRange", "Edge fade", (x + 600, y), interpolation_type="SMOOTHSTEP")
    n.set(sides.inputs["Value"], edge)
    sides.inputs["From Min"].default_value, sides.inputs["From Max"].default_value = 0.0, C.EDGE_FADE_PX / C.SIZE
    shift = 0.0
    for k, (rows, period, phase) in enumerate(C.STAGGER):
        wave = n.math(f"Stagger {k}", "SINE", n.math(f"Stagger {k} angle", "MULTIPLY_ADD", u, 2 * math.pi / period,
                                                     phase, at=(x + 150, y - 100 - 60 * k)),
                      at=(x + 300, y - 100 - 60 * k))
        shift = n.math(f"Stagger {k} rows", "MULTIPLY_ADD", wave, rows, shift, at=(x + 450, y - 100 - 60 * k))
    row = n.math("Fade row", "MULTIPLY_ADD", v, -C.SIZE, C.SIZE, at=(x + 150, y - 250))
    top = n.new("ShaderNodeMapRange", "Forehead fade", (x + 600, y - 150), interpolation_type="SMOOTHSTEP")
    n.set(top.inputs["Value"], row)
    n.set(top.inputs["From Min"], n.math("Fade gone", "ADD", shift, C.FADE_ROWS[1], at=(x + 450, y - 250)))
    n.set(top.inputs["From Max"], n.math("Fade starts", "ADD", shift, C.FADE_ROWS[0], at=(x + 450, y - 300)))
    centre, whole, gone = C.SIDES  # towards the temples, coming in above the band's middle row
    off = n.math("From centre", "ABSOLUTE", n.math("From centre+", "SUBTRACT", u, centre, at=(x + 150, y - 350)),
                 at=(x + 300, y - 350))
    side = n.new("ShaderNodeMapRange", "Temple fade", (x + 450, y - 400), interpolation_type="SMOOTHSTEP")
    n.set(side.inputs["Value"], off)
    side.inputs["From Min"].default_value, side.inputs["From Max"].default_value = gone, whole
    middle = C.BAND[0] + (C.BAND[1] - C.BAND[0]) / 2
    coming = n.new("ShaderNodeMapRange", "Temple fade rows", (x + 450, y - 500), interpolation_type="SMOOTHSTEP")
    n.set(coming.inputs["Value"], row)
    coming.inputs["From Min"].default_value, coming.inputs["From Max"].default_value = middle, C.BAND[0]
    lost = n.math("Temple lost", "MULTIPLY", n.math("Temple 1-side", "SUBTRACT", 1.0, side.outputs["Result"],
                                                    at=(x + 600, y - 400)), coming.outputs["Result"],
                  at=(x + 750, y - 400))
    kept = n.math("Temple kept", "SUBTRACT", 1.0, lost, at=(x + 900, y - 400))
    top_kept = n.math("Forehead kept", "MULTIPLY", top.outputs["Result"], kept, at=(x + 900, y - 150))
    return n.math("Detail weight", "MULTIPLY", sides.outputs["Result"], top_kept, at=(x + 1050, y))
