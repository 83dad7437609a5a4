"""Bilinear x2 upsampling rewritten for tract.

`rewrite_resize(model)` replaces every ONNX `Resize` that is PyTorch's
`F.interpolate(scale_factor=2, mode="bilinear", align_corners=False)` (mode linear, half_pixel,
scales [1, 1, 2, 2]) by what it computes, per axis: the neighbours with the edges clamped (two
slices and a concatenation each), `0.75 x + 0.25 neighbour` for the even and the odd outputs, and
an interleave (unsqueeze, concatenation, reshape to a shape taken from the input, so any input
size works). tract runs `Resize` with a generic resampler (11 % of the shipped micro model's time
under `perf`); the rewritten graph is element-wise work and copies. The weights are untouched.
`train/export.py` applies it; `tools/onnx_resize_to_lerp.py` applies it to an existing file.
"""
from __future__ import annotations

import numpy as np
from onnx import ModelProto, helper, numpy_helper

BIG = np.iinfo(np.int64).max


class NotBilinearX2(ValueError):
    """A `Resize` that this rewrite does not cover (another mode, transform or scale)."""


def _scales(g):
    s = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    for n in g.node:
        if n.op_type == "Constant" and n.attribute:
            s[n.output[0]] = numpy_helper.to_array(helper.get_attribute_value(n.attribute[0]))
    return s


def _is_bilinear_x2(n, scales):
    attrs = {a.name: helper.get_attribute_value(a) for a in n.attribute}
    return (attrs.get("mode") == b"linear" and attrs.get("coordinate_transformation_mode") == b"half_pixel"
            and len(n.input) >= 3 and n.input[2] in scales and list(scales[n.input[2]]) == [1, 1, 2, 2])


def rewrite_resize(m: ModelProto) -> tuple[ModelProto, int]:
    """Rewrites `m` in place; returns it and the number of `Resize` nodes replaced. Raises
    `NotBilinearX2` (and leaves `m` as it was) when some `Resize` is not a bilinear x2."""
    g = m.graph
    opset = max((o.version for o in m.opset_import if o.domain in ("", "ai.onnx")), default=0)
    if opset < 13:
        raise NotBilinearX2(f"opset {opset}: the rewrite needs 13 or later (Unsqueeze with axes input)")
    scales = _scales(g)
    for n in g.node:
        if n.op_type == "Resize" and not _is_bilinear_x2(n, scales):
            raise NotBilinearX2(f"Resize {n.name} is not a bilinear half-pixel x2 upsampling")
    have = {i.name for i in g.initializer}

    def const(name, arr):
        if name not in have:
            g.initializer.append(numpy_helper.from_array(np.asarray(arr), name))
            have.add(name)
        return name

    c025 = const("lerp_c025", np.array(0.25, dtype=np.float32))
    c075 = const("lerp_c075", np.array(0.75, dtype=np.float32))

    def i(v):
        return const(f"lerp_i64_{'m' if v < 0 else ''}{abs(v)}", np.array([v], dtype=np.int64))

    def slice_(nodes, x, start, end, axis, out):
        nodes.append(helper.make_node("Slice", [x, i(start), i(end), i(axis)], [out]))
        return out

    def upsample_axis(nodes, x, axis, p):
        first = slice_(nodes, x, 0, 1, axis, p + "_first")
        last = slice_(nodes, x, -1, BIG, axis, p + "_last")
        head = slice_(nodes, x, 0, -1, axis, p + "_head")
        tail = slice_(nodes, x, 1, BIG, axis, p + "_tail")
        prev, nxt = p + "_prev", p + "_next"
        nodes.append(helper.make_node("Concat", [first, head], [prev], axis=axis))
        nodes.append(helper.make_node("Concat", [tail, last], [nxt], axis=axis))
        x75 = p + "_x75"
        nodes.append(helper.make_node("Mul", [x, c075], [x75]))
        outs = []
        for side, nb in (("even", prev), ("odd", nxt)):
            q, o, u = f"{p}_{side}_q", f"{p}_{side}", f"{p}_{side}_u"
            nodes.append(helper.make_node("Mul", [nb, c025], [q]))
            nodes.append(helper.make_node("Add", [x75, q], [o]))
            nodes.append(helper.make_node("Unsqueeze", [o, i(axis + 1)], [u]))
            outs.append(u)
        st, shp, tgt, out = p + "_stack", p + "_shape", p + "_target", p + "_out"
        nodes.append(helper.make_node("Concat", outs, [st], axis=axis + 1))
        nodes.append(helper.make_node("Shape", [x], [shp]))
        if axis == 3:
            nodes.append(helper.make_node("Slice", [shp, i(0), i(3), i(0)], [p + "_s03"]))
            nodes.append(helper.make_node("Concat", [p + "_s03", i(-1)], [tgt], axis=0))
        else:
            nodes.append(helper.make_node("Slice", [shp, i(0), i(2), i(0)], [p + "_s02"]))
            nodes.append(helper.make_node("Slice", [shp, i(3), i(4), i(0)], [p + "_s34"]))
            nodes.append(helper.make_node("Concat", [p + "_s02", i(-1), p + "_s34"], [tgt], axis=0))
        nodes.append(helper.make_node("Reshape", [st, tgt], [out]))
        return out

    new_nodes, done = [], 0
    for n in g.node:
        if n.op_type != "Resize":
            new_nodes.append(n)
            continue
        p = n.name.strip("/").replace("/", "_") + f"_lerp{done}"
        h = upsample_axis(new_nodes, n.input[0], 2, p + "_h")
        w = upsample_axis(new_nodes, h, 3, p + "_w")
        new_nodes.append(helper.make_node("Identity", [w], [n.output[0]]))
        done += 1
    del g.node[:]
    g.node.extend(new_nodes)
    return m, done
