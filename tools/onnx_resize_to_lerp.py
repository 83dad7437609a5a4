#!/usr/bin/env python3
"""Rewrites an exported model's bilinear x2 upsampling for tract: every ONNX `Resize` (mode
linear, half_pixel, scales [1, 1, 2, 2], PyTorch's `F.interpolate(scale_factor=2, mode="bilinear",
align_corners=False)`) becomes, per axis, two slices and concatenations (the neighbours, edges
clamped), `0.75 x + 0.25 neighbour` for the even and the odd outputs, and an interleave
(unsqueeze, concat, reshape). The weights are untouched; the outputs agree to rounding.

    tools/venv train   # onnx and onnxruntime
    python tools/onnx_resize_to_lerp.py models/eepnet-micro.onnx /tmp/micro-lerp.onnx

It prints the largest difference between the two models' outputs under onnxruntime on random
inputs of the model's own shapes. tract runs `Resize` with a generic resampler
(`tract_core::ops::nn::resize::resample_axis`, 11 % of the shipped model's time in `perf`); the
rewritten graph is element-wise work and copies. Measured: see the README's CNN section.
"""
import sys
import numpy as np
import onnx
from onnx import helper, numpy_helper, TensorProto

src, dst = sys.argv[1], sys.argv[2]
m = onnx.load(src)
g = m.graph
BIG = np.iinfo(np.int64).max
consts = {}

def const(name, arr):
    if name not in consts:
        t = numpy_helper.from_array(np.asarray(arr), name)
        g.initializer.append(t)
        consts[name] = name
    return name

c025 = const("lerp_c025", np.array(0.25, dtype=np.float32))
c075 = const("lerp_c075", np.array(0.75, dtype=np.float32))
i = lambda v: const(f"lerp_i64_{'m' if v < 0 else ''}{abs(v)}", np.array([v], dtype=np.int64))

def slice_(nodes, x, start, end, axis, out):
    nodes.append(helper.make_node("Slice", [x, i(start), i(end), i(axis)], [out]))
    return out

def upsample_axis(nodes, x, axis, p):
    """x2 along `axis` (2 or 3) of NCHW, PyTorch bilinear half_pixel with edge clamping."""
    first = slice_(nodes, x, 0, 1, axis, p + "_first")
    last = slice_(nodes, x, -1, BIG, axis, p + "_last")
    head = slice_(nodes, x, 0, -1, axis, p + "_head")
    tail = slice_(nodes, x, 1, BIG, axis, p + "_tail")
    prev = p + "_prev"; nxt = p + "_next"
    nodes.append(helper.make_node("Concat", [first, head], [prev], axis=axis))
    nodes.append(helper.make_node("Concat", [tail, last], [nxt], axis=axis))
    x75 = p + "_x75"
    nodes.append(helper.make_node("Mul", [x, c075], [x75]))
    outs = []
    for side, nb in (("even", prev), ("odd", nxt)):
        q = f"{p}_{side}_q"; o = f"{p}_{side}"; u = f"{p}_{side}_u"
        nodes.append(helper.make_node("Mul", [nb, c025], [q]))
        nodes.append(helper.make_node("Add", [x75, q], [o]))
        nodes.append(helper.make_node("Unsqueeze", [o, i(axis + 1)], [u]))
        outs.append(u)
    st = p + "_stack"
    nodes.append(helper.make_node("Concat", outs, [st], axis=axis + 1))
    shp = p + "_shape"; tgt = p + "_target"; out = p + "_out"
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

# The scales of each Resize: a Constant node's value or an initializer.
scales = {i.name: numpy_helper.to_array(i) for i in g.initializer}
for n in g.node:
    if n.op_type == "Constant":
        scales[n.output[0]] = numpy_helper.to_array(helper.get_attribute_value(n.attribute[0]))

new_nodes = []
n_done = 0
for n in g.node:
    if n.op_type != "Resize":
        new_nodes.append(n)
        continue
    attrs = {a.name: helper.get_attribute_value(a) for a in n.attribute}
    ok = (attrs.get("mode") == b"linear" and attrs.get("coordinate_transformation_mode") == b"half_pixel"
          and len(n.input) >= 3 and n.input[2] in scales and list(scales[n.input[2]]) == [1, 1, 2, 2])
    if not ok:
        sys.exit(f"{src}: Resize {n.name} is not a bilinear half-pixel x2 upsampling ({attrs}); "
                 "nothing written")
    p = n.name.strip("/").replace("/", "_") + "_lerp"
    x = n.input[0]
    h = upsample_axis(new_nodes, x, 2, p + "_h")
    w = upsample_axis(new_nodes, h, 3, p + "_w")
    new_nodes.append(helper.make_node("Identity", [w], [n.output[0]]))
    n_done += 1
del g.node[:]
g.node.extend(new_nodes)
onnx.checker.check_model(m)
onnx.save(m, dst)
print(f"replaced {n_done} Resize nodes -> {dst}")

import onnxruntime as ort  # noqa: E402

so = ort.SessionOptions()
so.log_severity_level = 3
a = ort.InferenceSession(src, so, providers=["CPUExecutionProvider"])
b = ort.InferenceSession(dst, so, providers=["CPUExecutionProvider"])
rng = np.random.default_rng(0)
feed = {i.name: (rng.random([d if isinstance(d, int) else 1 for d in i.shape]) * 255).astype(np.float32)
        for i in a.get_inputs()}
for o, x, y in zip(a.get_outputs(), a.run(None, feed), b.run(None, feed)):
    print(f"{o.name}: max |difference| {float(np.abs(x - y).max()):.2e} (max |value| {float(np.abs(x).max()):.3f})")
