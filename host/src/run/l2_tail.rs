//! The descriptor heads' L2 normalisation, run beside tract instead of inside it.
//!
//! The exported heads end in `d = x / sqrt(sum_c x_c^2 + eps)` per pixel (ONNX `Mul(x, x)`,
//! `ReduceSum` over the channel axis with `keepdims`, `Add eps`, `Sqrt`, `Div`). tract runs that
//! tail slowly: on the shipped model its two broadcast `Div`s alone took 1.7 ms of the 25 ms a
//! frame (`eepnet features --profile --repeats 20`, 2-core AMD EPYC), about 3 ns an element. Where
//! a graph output is that tail, [`find`] names the tensor `x` it normalises, the loader makes
//! `x` the plan's output, and [`normalise`] applies the tail to tract's result, channel plane by
//! channel plane. Any other output is left to tract.

use tract_onnx::pb::{GraphProto, NodeProto, TensorProto};

/// An L2-normalisation tail found at a graph output.
#[derive(Debug, Clone, PartialEq)]
pub struct L2Tail {
    /// The tensor the tail normalises (the plan's output instead of the graph's).
    pub input: String,
    /// The `eps` under the square root.
    pub eps: f32,
}

/// The tail that produces graph output `output`, if it is exactly `x / sqrt(sum_1(x * x) + eps)`
/// with the sum over axis 1 (channels) kept as a dimension and `eps` a finite non-negative
/// scalar; `None` for anything else.
pub fn find(graph: &GraphProto, output: &str) -> Option<L2Tail> {
    let div = producer(graph, output, "Div")?;
    let x = div.input.first()?;
    let sqrt = producer(graph, div.input.get(1)?, "Sqrt")?;
    let add = producer(graph, sqrt.input.first()?, "Add")?;
    let [a, b] = add.input.as_slice() else {
        return None;
    };
    let (sum, eps) = match (
        producer(graph, a, "ReduceSum"),
        producer(graph, b, "ReduceSum"),
    ) {
        (Some(s), None) => (s, scalar(graph, b)?),
        (None, Some(s)) => (s, scalar(graph, a)?),
        _ => return None,
    };
    if !(eps.is_finite() && eps >= 0.0 && sums_channels(graph, sum)) {
        return None;
    }
    let square = producer(graph, sum.input.first()?, "Mul")?;
    if square.input.len() != 2 || square.input.iter().any(|i| i != x) {
        return None;
    }
    Some(L2Tail {
        input: x.clone(),
        eps,
    })
}

/// Normalises each pixel's `channels`-vector of a channel-major map (`C x H x W`, `data.len()` a
/// multiple of `channels`) to unit length, `x / sqrt(sum x^2 + eps)`, as the tail does.
pub fn normalise(data: &mut [f32], channels: usize, eps: f32) {
    if channels == 0 || !data.len().is_multiple_of(channels) {
        return;
    }
    let plane = data.len() / channels;
    let mut scale = vec![eps; plane];
    for c in data.chunks_exact(plane) {
        for (s, &v) in scale.iter_mut().zip(c) {
            *s += v * v;
        }
    }
    for s in &mut scale {
        *s = 1.0 / s.sqrt();
    }
    for c in data.chunks_exact_mut(plane) {
        for (v, &s) in c.iter_mut().zip(&scale) {
            *v *= s;
        }
    }
}

/// `src`, a channel-major map (`C x H x W`, `src.len()` a multiple of `channels`), into `dst`
/// pixel-major (`H x W x C`: each cell's vector side by side, the layout the core samples
/// fastest, `eepnet_core::frontend::DescriptorLayout`), each vector scaled as [`normalise`]
/// scales it when `eps` is given (the same operations, so the same bits), copied as it is when
/// not. `dst` is left empty for a length that is not a multiple of `channels`.
pub fn to_pixel_major(src: &[f32], channels: usize, eps: Option<f32>, dst: &mut Vec<f32>) {
    dst.clear();
    if channels == 0 || src.is_empty() || !src.len().is_multiple_of(channels) {
        return;
    }
    let plane = src.len() / channels;
    let scale = match eps {
        Some(eps) => {
            let mut scale = vec![eps; plane];
            for c in src.chunks_exact(plane) {
                for (s, &v) in scale.iter_mut().zip(c) {
                    *s += v * v;
                }
            }
            scale.iter_mut().for_each(|s| *s = 1.0 / s.sqrt());
            Some(scale)
        }
        None => None,
    };
    dst.resize(src.len(), 0.0);
    // Plane by plane: the reads stream, and the rows that 16 channels in a row write stay in
    // L2. Reading 16 cells across all 64 planes at a time was slower (64 interleaved streams,
    // the planes a multiple of 4 KiB apart); tiles of 16 cells x 16 channels measured the same
    // as this (`perf` on `eval`, 2-core AMD EPYC).
    for (c, ch) in src.chunks_exact(plane).enumerate() {
        let cells = dst.chunks_exact_mut(channels).zip(ch);
        match &scale {
            Some(scale) => {
                for ((row, &v), &s) in cells.zip(scale) {
                    row[c] = v * s;
                }
            }
            None => cells.for_each(|(row, &v)| row[c] = v),
        }
    }
}

/// The node of type `op` that outputs `tensor`.
fn producer<'g>(graph: &'g GraphProto, tensor: &str, op: &str) -> Option<&'g NodeProto> {
    graph
        .node
        .iter()
        .find(|n| n.output.iter().any(|o| o == tensor))
        .filter(|n| n.op_type == op && n.domain.is_empty())
}

/// Whether a `ReduceSum` sums axis 1 only and keeps it: `axes` from its second input (opset 13
/// on) or its attribute, `keepdims` 1 (the default).
fn sums_channels(graph: &GraphProto, sum: &NodeProto) -> bool {
    let attr = |name: &str| sum.attribute.iter().find(|a| a.name == name);
    let keep = attr("keepdims").is_none_or(|a| a.i == 1);
    let axes: Option<Vec<i64>> = match sum.input.get(1) {
        Some(name) => tensor(graph, name).and_then(ints),
        None => attr("axes").map(|a| a.ints.clone()),
    };
    keep && axes.as_deref() == Some(&[1])
}

/// The tensor named `name`: an initializer or a `Constant` node's value.
fn tensor<'g>(graph: &'g GraphProto, name: &str) -> Option<&'g TensorProto> {
    graph
        .initializer
        .iter()
        .find(|t| t.name == name)
        .or_else(|| {
            producer(graph, name, "Constant")?
                .attribute
                .iter()
                .find(|a| a.name == "value")?
                .t
                .as_ref()
        })
}

/// A float scalar (or one-element) tensor's value.
fn scalar(graph: &GraphProto, name: &str) -> Option<f32> {
    let t = tensor(graph, name)?;
    const FLOAT: i32 = 1;
    if t.data_type != FLOAT || t.dims.len() > 1 || t.dims.iter().product::<i64>() != 1 {
        return None;
    }
    match (t.float_data.as_slice(), t.raw_data.as_slice()) {
        ([v], _) => Some(*v),
        ([], [a, b, c, d]) => Some(f32::from_le_bytes([*a, *b, *c, *d])),
        _ => None,
    }
}

/// An int64 tensor's values.
fn ints(t: &TensorProto) -> Option<Vec<i64>> {
    const INT64: i32 = 7;
    if t.data_type != INT64 {
        return None;
    }
    if !t.int64_data.is_empty() {
        return Some(t.int64_data.clone());
    }
    t.raw_data.len().is_multiple_of(8).then(|| {
        t.raw_data
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tract_onnx::pb::AttributeProto;

    fn node(op: &str, inputs: &[&str], output: &str) -> NodeProto {
        NodeProto {
            op_type: op.into(),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.into()],
            name: format!("/{output}"),
            ..Default::default()
        }
    }

    fn constant_f32(output: &str, v: f32) -> NodeProto {
        let mut n = node("Constant", &[], output);
        n.attribute.push(AttributeProto {
            name: "value".into(),
            t: Some(TensorProto {
                data_type: 1,
                raw_data: v.to_le_bytes().to_vec(),
                ..Default::default()
            }),
            ..Default::default()
        });
        n
    }

    fn axes(name: &str, v: &[i64]) -> TensorProto {
        TensorProto {
            name: name.into(),
            data_type: 7,
            dims: vec![v.len() as i64],
            int64_data: v.to_vec(),
            ..Default::default()
        }
    }

    /// The head's tail as the exporter writes it, with the sum over `sum_axes`.
    fn graph(sum_axes: &[i64]) -> GraphProto {
        GraphProto {
            node: vec![
                node("Conv", &["f", "w"], "x"),
                node("Mul", &["x", "x"], "sq"),
                node("ReduceSum", &["sq", "axes"], "sum"),
                constant_f32("eps", 1e-6),
                node("Add", &["sum", "eps"], "sum_eps"),
                node("Sqrt", &["sum_eps"], "norm"),
                node("Div", &["x", "norm"], "desc"),
            ],
            initializer: vec![axes("axes", sum_axes)],
            ..Default::default()
        }
    }

    #[test]
    fn the_exported_tail_is_found_and_nothing_else() {
        let g = graph(&[1]);
        assert_eq!(
            find(&g, "desc"),
            Some(L2Tail {
                input: "x".into(),
                eps: 1e-6
            })
        );
        // Not an output of the tail, a sum over another axis, a Mul of two tensors.
        assert_eq!(find(&g, "x"), None);
        assert_eq!(find(&graph(&[2]), "desc"), None);
        assert_eq!(find(&graph(&[1, 2]), "desc"), None);
        let mut two = graph(&[1]);
        two.node[1].input[1] = "f".into();
        assert_eq!(find(&two, "desc"), None);
        // The Div's operands swapped (the norm over x), the sum's dimension dropped, a
        // negative eps: none is the tail.
        let mut swapped = graph(&[1]);
        swapped.node[6].input.reverse();
        assert_eq!(find(&swapped, "desc"), None);
        let mut flat = graph(&[1]);
        flat.node[2].attribute.push(tract_onnx::pb::AttributeProto {
            name: "keepdims".into(),
            i: 0,
            ..Default::default()
        });
        assert_eq!(find(&flat, "desc"), None);
        let mut negative = graph(&[1]);
        negative.node[3] = constant_f32("eps", -1.0);
        assert_eq!(find(&negative, "desc"), None);
        // eps on the other side of the Add is still the tail.
        let mut other = graph(&[1]);
        other.node[4].input.reverse();
        assert_eq!(find(&other, "desc").map(|t| t.eps), Some(1e-6));
    }

    #[test]
    fn the_pixel_major_copy_is_the_normalised_map_transposed() {
        // 3 channels over 37 cells, values of both signs.
        let src: Vec<f32> = (0..3 * 37)
            .map(|k| ((k * 7919) % 101) as f32 * 0.1 - 5.0)
            .collect();
        let mut normalised = src.clone();
        normalise(&mut normalised, 3, 1e-12);
        let (mut pm, mut copy) = (Vec::new(), Vec::new());
        to_pixel_major(&src, 3, Some(1e-12), &mut pm);
        to_pixel_major(&src, 3, None, &mut copy);
        assert_eq!(pm.len(), src.len());
        for p in 0..37 {
            for c in 0..3 {
                assert_eq!(pm[p * 3 + c].to_bits(), normalised[c * 37 + p].to_bits());
                assert_eq!(copy[p * 3 + c], src[c * 37 + p]);
            }
        }
        to_pixel_major(&src[..7], 3, None, &mut copy);
        assert!(
            copy.is_empty(),
            "a length that is not a multiple of the channels"
        );
    }

    #[test]
    fn normalise_follows_the_formula_per_pixel() {
        // 3 channels x 2 pixels, channel-major: pixel 0 is (3, 4, 0), pixel 1 (1, 0, 2).
        let mut d = [3.0f32, 1.0, 4.0, 0.0, 0.0, 2.0];
        normalise(&mut d, 3, 0.0);
        let r5 = 1.0 / 5.0f32.sqrt();
        let want = [0.6, r5, 0.8, 0.0, 0.0, 2.0 * r5];
        for (g, w) in d.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{d:?}");
        }
        // eps under the root: an all-zero pixel stays zero, a (1, 1) pixel becomes 1 / sqrt 3.
        let mut z = [0.0f32, 1.0, 0.0, 1.0];
        normalise(&mut z, 2, 1.0);
        let r3 = 1.0 / 3.0f32.sqrt();
        for (g, w) in z.iter().zip([0.0, r3, 0.0, r3]) {
            assert!((g - w).abs() < 1e-6, "{z:?}");
        }
        // A length that is not a whole number of pixels is left alone.
        let mut odd = [1.0f32; 5];
        normalise(&mut odd, 2, 0.0);
        assert_eq!(odd, [1.0; 5]);
    }
}
