//! The suite of named gradient checks: every op of the engine on seeded random inputs,
//! including broadcasting shapes, segment ops with repeated and empty groups, several conv
//! geometries, and functions that reuse an input. The unit tests run it, and so does
//! `mmdegat gradcheck`, so a user can see every op verified on their own machine.
//!
//! Inputs are drawn away from the points where an op is not differentiable (ReLU's kink,
//! clamp bounds, min/max ties), where a finite difference is meaningless.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::error::Result;
use super::ops::edge_attention::EdgeGraph;
use super::tape::{Indices, Tape, Tensor, Var};

/// A function of the inputs recorded on a tape.
pub type CheckFn = Box<dyn Fn(&mut Tape<f64>, &[Var]) -> Result<Var> + Send + Sync>;

/// One named gradient check: a function and the inputs to check it at.
pub struct OpCheck {
    /// What is checked, e.g. `"add [3,1,4]+[5,1]"`.
    pub name: String,
    /// The op (tape method) the check is for, used to verify every op is covered.
    pub op: &'static str,
    /// Inputs (all differentiated).
    pub inputs: Vec<Tensor<f64>>,
    /// The function.
    pub f: CheckFn,
}

/// Every public op of [`Tape`]; [`suite`] must contain a check for each.
pub const OPS: &[&str] = &[
    "add",
    "sub",
    "mul",
    "div",
    "minimum",
    "maximum",
    "neg",
    "add_scalar",
    "mul_scalar",
    "exp",
    "log",
    "sqrt",
    "square",
    "tanh",
    "sigmoid",
    "relu",
    "leaky_relu",
    "elu",
    "clamp",
    "sum_axes",
    "mean_axes",
    "sum_all",
    "mean_all",
    "matmul",
    "reshape",
    "permute",
    "transpose",
    "concat",
    "slice",
    "index_select",
    "scatter_add",
    "spmm",
    "segment_softmax",
    "softmax",
    "log_softmax",
    "conv2d",
    "layer_norm",
    "edge_attention",
    "custom",
];

/// Seeded random tensors for checks.
pub struct Gen(ChaCha8Rng);

impl Gen {
    /// A generator with a fixed seed.
    pub fn new(seed: u64) -> Self {
        Gen(ChaCha8Rng::seed_from_u64(seed))
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, shape: &[usize], lo: f64, hi: f64) -> Tensor<f64> {
        Tensor::from_shape_simple_fn(shape.to_vec(), || self.0.random_range(lo..hi))
    }

    /// Uniform magnitude in `[lo, hi)` with a random sign: values stay away from zero.
    pub fn signed(&mut self, shape: &[usize], lo: f64, hi: f64) -> Tensor<f64> {
        Tensor::from_shape_simple_fn(shape.to_vec(), || {
            let m = self.0.random_range(lo..hi);
            if self.0.random_bool(0.5) {
                m
            } else {
                -m
            }
        })
    }

    /// `n` indices uniform in `0..bound`.
    pub fn indices(&mut self, n: usize, bound: usize) -> Indices {
        (0..n).map(|_| self.0.random_range(0..bound)).collect::<Vec<_>>().into()
    }
}

fn check(name: impl Into<String>, op: &'static str, inputs: Vec<Tensor<f64>>, f: CheckFn) -> OpCheck {
    OpCheck { name: name.into(), op, inputs, f }
}

/// Binary-op checks over broadcasting shape pairs.
fn binary_checks(g: &mut Gen, out: &mut Vec<OpCheck>) {
    let pairs: &[(&[usize], &[usize])] = &[
        (&[3, 4], &[3, 4]),
        (&[3, 1, 4], &[5, 1]),
        (&[2, 3], &[3]),
        (&[4, 1], &[1, 5]),
        (&[], &[2, 2]),
        (&[3, 4, 2], &[3, 4, 1]),
        (&[3, 1], &[3, 4]),
        (&[2, 3, 4], &[2, 1, 4]),
        (&[2, 1, 1, 3], &[2, 2, 2, 3]),
    ];
    for &(sa, sb) in pairs {
        let tag = format!("{sa:?}.{sb:?}");
        out.push(check(
            format!("add {tag}"),
            "add",
            vec![g.uniform(sa, -1.0, 1.0), g.uniform(sb, -1.0, 1.0)],
            Box::new(|t, v| t.add(v[0], v[1])),
        ));
        out.push(check(
            format!("sub {tag}"),
            "sub",
            vec![g.uniform(sa, -1.0, 1.0), g.uniform(sb, -1.0, 1.0)],
            Box::new(|t, v| t.sub(v[0], v[1])),
        ));
        out.push(check(
            format!("mul {tag}"),
            "mul",
            vec![g.uniform(sa, -1.0, 1.0), g.uniform(sb, -1.0, 1.0)],
            Box::new(|t, v| t.mul(v[0], v[1])),
        ));
        out.push(check(
            format!("div {tag}"),
            "div",
            vec![g.uniform(sa, -1.0, 1.0), g.signed(sb, 0.5, 2.0)],
            Box::new(|t, v| t.div(v[0], v[1])),
        ));
    }
    // min/max on equal shapes and a broadcast pair: b = a +- [0.1, 1) keeps them apart.
    for (sa, sb) in [(vec![3, 4], vec![3, 4]), (vec![2, 3], vec![3])] {
        let a = g.uniform(&sa, -1.0, 1.0);
        let b = g.uniform(&sb, -1.0, 1.0);
        // Where b broadcasts, push a away from every b it meets: draw a, then separate.
        let bb = b.broadcast(a.raw_dim()).expect("broadcastable").to_owned();
        let a = ndarray::Zip::from(&a)
            .and(&bb)
            .map_collect(|&x, &y| if (x - y).abs() < 0.1 { y + 0.1 + x.abs() } else { x });
        let tag = format!("{sa:?}.{sb:?}");
        out.push(check(
            format!("minimum {tag}"),
            "minimum",
            vec![a.clone(), b.clone()],
            Box::new(|t, v| t.minimum(v[0], v[1])),
        ));
        out.push(check(format!("maximum {tag}"), "maximum", vec![a, b], Box::new(|t, v| t.maximum(v[0], v[1]))));
    }
}

fn unary_checks(g: &mut Gen, out: &mut Vec<OpCheck>) {
    let s = [3, 5];
    out.push(check("neg", "neg", vec![g.uniform(&s, -2.0, 2.0)], Box::new(|t, v| Ok(t.neg(v[0])))));
    out.push(check(
        "add_scalar",
        "add_scalar",
        vec![g.uniform(&s, -2.0, 2.0)],
        Box::new(|t, v| Ok(t.add_scalar(v[0], 0.7))),
    ));
    out.push(check(
        "mul_scalar",
        "mul_scalar",
        vec![g.uniform(&s, -2.0, 2.0)],
        Box::new(|t, v| Ok(t.mul_scalar(v[0], -1.3))),
    ));
    out.push(check("exp", "exp", vec![g.uniform(&s, -2.0, 2.0)], Box::new(|t, v| Ok(t.exp(v[0])))));
    out.push(check("log", "log", vec![g.uniform(&s, 0.5, 3.0)], Box::new(|t, v| Ok(t.log(v[0])))));
    out.push(check("sqrt", "sqrt", vec![g.uniform(&s, 0.5, 3.0)], Box::new(|t, v| Ok(t.sqrt(v[0])))));
    out.push(check("square", "square", vec![g.uniform(&s, -2.0, 2.0)], Box::new(|t, v| Ok(t.square(v[0])))));
    out.push(check("tanh", "tanh", vec![g.uniform(&s, -2.0, 2.0)], Box::new(|t, v| Ok(t.tanh(v[0])))));
    out.push(check("sigmoid", "sigmoid", vec![g.uniform(&s, -3.0, 3.0)], Box::new(|t, v| Ok(t.sigmoid(v[0])))));
    out.push(check("relu", "relu", vec![g.signed(&s, 0.05, 2.0)], Box::new(|t, v| Ok(t.relu(v[0])))));
    out.push(check(
        "leaky_relu",
        "leaky_relu",
        vec![g.signed(&s, 0.05, 2.0)],
        Box::new(|t, v| Ok(t.leaky_relu(v[0], 0.2))),
    ));
    out.push(check("elu", "elu", vec![g.signed(&s, 0.05, 2.0)], Box::new(|t, v| Ok(t.elu(v[0], 1.0)))));
    // Values inside and outside [-0.8, 0.8] but never within 0.05 of a bound.
    let c = g.signed(&s, 0.05, 2.0).mapv(|x: f64| if (x.abs() - 0.8).abs() < 0.05 { x * 1.2 } else { x });
    out.push(check("clamp", "clamp", vec![c], Box::new(|t, v| Ok(t.clamp(v[0], -0.8, 0.8)))));
}

fn reduce_and_shape_checks(g: &mut Gen, out: &mut Vec<OpCheck>) {
    let x = [2, 3, 4];
    out.push(check(
        "sum_axes [1]",
        "sum_axes",
        vec![g.uniform(&x, -1.0, 1.0)],
        Box::new(|t, v| t.sum_axes(v[0], &[1], false)),
    ));
    out.push(check(
        "sum_axes [0,2] keepdim",
        "sum_axes",
        vec![g.uniform(&x, -1.0, 1.0)],
        Box::new(|t, v| t.sum_axes(v[0], &[0, 2], true)),
    ));
    out.push(check(
        "mean_axes [2]",
        "mean_axes",
        vec![g.uniform(&x, -1.0, 1.0)],
        Box::new(|t, v| t.mean_axes(v[0], &[2], false)),
    ));
    out.push(check(
        "mean_axes [0,1] keepdim",
        "mean_axes",
        vec![g.uniform(&x, -1.0, 1.0)],
        Box::new(|t, v| t.mean_axes(v[0], &[0, 1], true)),
    ));
    out.push(check("sum_all", "sum_all", vec![g.uniform(&x, -1.0, 1.0)], Box::new(|t, v| Ok(t.sum_all(v[0])))));
    out.push(check("mean_all", "mean_all", vec![g.uniform(&x, -1.0, 1.0)], Box::new(|t, v| Ok(t.mean_all(v[0])))));
    out.push(check(
        "matmul [3,4]x[4,5]",
        "matmul",
        vec![g.uniform(&[3, 4], -1.0, 1.0), g.uniform(&[4, 5], -1.0, 1.0)],
        Box::new(|t, v| t.matmul(v[0], v[1])),
    ));
    out.push(check(
        "matmul [2,3,4]x[2,4,2]",
        "matmul",
        vec![g.uniform(&[2, 3, 4], -1.0, 1.0), g.uniform(&[2, 4, 2], -1.0, 1.0)],
        Box::new(|t, v| t.matmul(v[0], v[1])),
    ));
    out.push(check(
        "matmul [2,3,4]x[4,5]",
        "matmul",
        vec![g.uniform(&[2, 3, 4], -1.0, 1.0), g.uniform(&[4, 5], -1.0, 1.0)],
        Box::new(|t, v| t.matmul(v[0], v[1])),
    ));
    out.push(check("reshape", "reshape", vec![g.uniform(&x, -1.0, 1.0)], Box::new(|t, v| t.reshape(v[0], &[4, 6]))));
    out.push(check(
        "permute [2,0,1]",
        "permute",
        vec![g.uniform(&x, -1.0, 1.0)],
        Box::new(|t, v| t.permute(v[0], &[2, 0, 1])),
    ));
    out.push(check(
        "transpose 0,2",
        "transpose",
        vec![g.uniform(&x, -1.0, 1.0)],
        Box::new(|t, v| t.transpose(v[0], 0, 2)),
    ));
    out.push(check(
        "concat axis 1",
        "concat",
        vec![g.uniform(&[2, 1, 4], -1.0, 1.0), g.uniform(&[2, 3, 4], -1.0, 1.0), g.uniform(&[2, 2, 4], -1.0, 1.0)],
        Box::new(|t, v| t.concat(v, 1)),
    ));
    out.push(check(
        "slice axis 2 1..3",
        "slice",
        vec![g.uniform(&x, -1.0, 1.0)],
        Box::new(|t, v| t.slice(v[0], 2, 1, 3)),
    ));
    out.push(check("softmax axis 1", "softmax", vec![g.uniform(&x, -2.0, 2.0)], Box::new(|t, v| t.softmax(v[0], 1))));
    out.push(check("softmax axis 2", "softmax", vec![g.uniform(&x, -2.0, 2.0)], Box::new(|t, v| t.softmax(v[0], 2))));
    out.push(check(
        "log_softmax axis 0",
        "log_softmax",
        vec![g.uniform(&x, -2.0, 2.0)],
        Box::new(|t, v| t.log_softmax(v[0], 0)),
    ));
    out.push(check(
        "log_softmax axis 2",
        "log_softmax",
        vec![g.uniform(&x, -2.0, 2.0)],
        Box::new(|t, v| t.log_softmax(v[0], 2)),
    ));
    out.push(check(
        "layer_norm [4,6]",
        "layer_norm",
        vec![g.uniform(&[4, 6], -2.0, 2.0), g.uniform(&[6], 0.5, 1.5), g.uniform(&[6], -0.5, 0.5)],
        Box::new(|t, v| t.layer_norm(v[0], v[1], v[2], 1e-5)),
    ));
    out.push(check(
        "layer_norm [2,3,5]",
        "layer_norm",
        vec![g.uniform(&[2, 3, 5], -2.0, 2.0), g.uniform(&[5], 0.5, 1.5), g.uniform(&[5], -0.5, 0.5)],
        Box::new(|t, v| t.layer_norm(v[0], v[1], v[2], 1e-5)),
    ));
}

/// Segment ops: 7 rows into 5 segments where segment 1 repeats and segment 4 is empty.
fn segment_checks(g: &mut Gen, out: &mut Vec<OpCheck>) {
    let idx: Indices = Arc::from(vec![0, 1, 1, 3, 1, 0, 2]);
    let (i1, i2, i3) = (idx.clone(), idx.clone(), idx.clone());
    out.push(check(
        "index_select repeated rows",
        "index_select",
        vec![g.uniform(&[5, 3], -1.0, 1.0)],
        Box::new(move |t, v| t.index_select(v[0], &i1)),
    ));
    out.push(check(
        "scatter_add repeated+empty",
        "scatter_add",
        vec![g.uniform(&[7, 3], -1.0, 1.0)],
        Box::new(move |t, v| t.scatter_add(v[0], &i2, 5)),
    ));
    let (src, dst): (Indices, Indices) = (Arc::from(vec![4, 0, 4, 2, 1, 0, 3]), idx.clone());
    out.push(check(
        "spmm repeated+empty, x and w",
        "spmm",
        vec![g.uniform(&[5, 3], -1.0, 1.0), g.uniform(&[7, 1], -1.0, 1.0)],
        Box::new(move |t, v| t.spmm(v[0], v[1], &src, &dst, 5)),
    ));
    out.push(check(
        "segment_softmax [7,2] repeated+empty",
        "segment_softmax",
        vec![g.uniform(&[7, 2], -2.0, 2.0)],
        Box::new(move |t, v| t.segment_softmax(v[0], &i3, 5)),
    ));
    let i4 = idx.clone();
    out.push(check(
        "segment_softmax [7] 1-D",
        "segment_softmax",
        vec![g.uniform(&[7], -2.0, 2.0)],
        Box::new(move |t, v| t.segment_softmax(v[0], &i4, 5)),
    ));
}

/// Fused edge attention on 5 nodes and 11 edges, listed out of `dst` order: node 0 receives
/// four edges (two of them both `2 -> 0`), node 2 three (two `1 -> 2`), node 4 a self-loop and
/// one more, node 3 nothing. Every `z` stays at least 0.05 from LeakyReLU's kink: `zi` has
/// magnitude in `[0.8, 1.6)` and `|zj + e we| <= 0.3 + De 1.0 0.15 <= 0.75` for `De <= 3`.
/// Both branches are taken, since `zi`'s signs are random.
fn edge_attention_checks(g: &mut Gen, out: &mut Vec<OpCheck>) {
    let src: Indices = Arc::from(vec![2, 0, 1, 4, 2, 3, 1, 3, 4, 1, 0]);
    let dst: Indices = Arc::from(vec![0, 1, 0, 4, 0, 0, 2, 4, 1, 2, 2]);
    let (n, edges) = (5, src.len());
    for (heads, dh, de, slope) in [(3, 2, 3, 0.2), (2, 3, 2, 0.1), (1, 9, 1, 0.2)] {
        let d = heads * dh;
        let inputs = vec![
            g.signed(&[n, d], 0.8, 1.6),
            g.uniform(&[n, d], -0.3, 0.3),
            g.uniform(&[edges, de], -1.0, 1.0),
            g.uniform(&[de, d], -0.15, 0.15),
            g.signed(&[heads, dh], 0.3, 1.5),
        ];
        let (s, t) = (src.clone(), dst.clone());
        out.push(check(
            format!("edge_attention {heads} heads x {dh}, De {de}, repeated+empty"),
            "edge_attention",
            inputs,
            Box::new(move |tp, v| {
                Ok(tp.edge_attention([v[0], v[1], v[2], v[3], v[4]], EdgeGraph::new(&s, &t, n), slope)?.0)
            }),
        ));
    }
    // One input as both zi and zj: the two gradients accumulate in one slot. Column signs are
    // shared by all rows, so |zi[dst] + zi[src]| >= 1.0 keeps z clear of the kink.
    let sign = g.signed(&[4], 1.0, 1.0001).mapv(f64::signum);
    let z = g.uniform(&[n, 4], 0.5, 1.0) * &sign;
    let inputs =
        vec![z, g.uniform(&[edges, 3], -1.0, 1.0), g.uniform(&[3, 4], -0.15, 0.15), g.signed(&[2, 2], 0.3, 1.5)];
    let (s, t) = (src.clone(), dst.clone());
    out.push(check(
        "edge_attention zi = zj (one input twice)",
        "edge_attention",
        inputs,
        Box::new(move |tp, v| Ok(tp.edge_attention([v[0], v[0], v[1], v[2], v[3]], EdgeGraph::new(&s, &t, n), 0.2)?.0)),
    ));
}

fn conv_checks(g: &mut Gen, out: &mut Vec<OpCheck>) {
    // (batch, c_in, h, w, c_out, k, stride, pad)
    let geoms = [
        (2, 2, 5, 5, 3, 3, 1, 1),
        (1, 1, 6, 5, 2, 3, 2, 0),
        (2, 2, 7, 7, 2, 5, 2, 2),
        (1, 3, 4, 4, 2, 1, 1, 0),
        (1, 1, 5, 6, 1, 2, 3, 1),
    ];
    for (b, c, h, w, o, k, s, p) in geoms {
        let name = format!("conv2d b{b} c{c} {h}x{w} o{o} k{k} s{s} p{p}");
        let inputs =
            vec![g.uniform(&[b, c, h, w], -1.0, 1.0), g.uniform(&[o, c, k, k], -1.0, 1.0), g.uniform(&[o], -1.0, 1.0)];
        out.push(check(name, "conv2d", inputs, Box::new(move |t, v| t.conv2d(v[0], v[1], Some(v[2]), s, p))));
    }
    let inputs = vec![g.uniform(&[1, 2, 4, 4], -1.0, 1.0), g.uniform(&[2, 2, 3, 3], -1.0, 1.0)];
    out.push(check("conv2d no bias", "conv2d", inputs, Box::new(|t, v| t.conv2d(v[0], v[1], None, 1, 1))));
}

/// Functions that use an input several times, so gradient accumulation is exercised.
fn reuse_checks(g: &mut Gen, out: &mut Vec<OpCheck>) {
    out.push(check(
        "reuse: x*x + exp(x) * x",
        "mul",
        vec![g.uniform(&[3, 3], -1.0, 1.0)],
        Box::new(|t, v| {
            let a = t.mul(v[0], v[0])?;
            let e = t.exp(v[0]);
            let b = t.mul(e, v[0])?;
            t.add(a, b)
        }),
    ));
    out.push(check(
        "reuse: tanh(x W) W^T + x (residual)",
        "matmul",
        vec![g.uniform(&[2, 4], -1.0, 1.0), g.uniform(&[4, 4], -1.0, 1.0)],
        Box::new(|t, v| {
            let h = t.matmul(v[0], v[1])?;
            let h = t.tanh(h);
            let wt = t.transpose(v[1], 0, 1)?;
            let h = t.matmul(h, wt)?;
            t.add(h, v[0])
        }),
    ));
    out.push(check(
        "custom: y = x^3 with backward 3x^2",
        "custom",
        vec![g.uniform(&[2, 3], -1.0, 1.0)],
        Box::new(|t, v| {
            let y = t.value(v[0]).mapv(|x| x * x * x);
            Ok(t.custom(&[v[0]], y, Box::new(|g, xs, _| vec![g * &xs[0].mapv(|x| 3.0 * x * x)])))
        }),
    ));
}

/// The whole suite, built from a fixed seed (the same inputs on every machine).
pub fn suite() -> Vec<OpCheck> {
    let mut g = Gen::new(2024);
    let mut out = Vec::new();
    binary_checks(&mut g, &mut out);
    unary_checks(&mut g, &mut out);
    reduce_and_shape_checks(&mut g, &mut out);
    segment_checks(&mut g, &mut out);
    conv_checks(&mut g, &mut out);
    reuse_checks(&mut g, &mut out);
    // Last, so the checks before it keep the inputs they always had.
    edge_attention_checks(&mut g, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::GradCheck;

    #[test]
    fn every_check_in_the_suite_passes() {
        let checker = GradCheck::default();
        let mut failures = Vec::new();
        for case in suite() {
            let report = checker.run(&case.f, &case.inputs).unwrap();
            assert!(report.checked > 0, "{} checked nothing", case.name);
            if !report.passed() {
                failures.push(format!("{}: {report}", case.name));
            }
        }
        assert!(failures.is_empty(), "failed: {failures:#?}");
    }

    #[test]
    fn the_suite_covers_every_op() {
        let cases = suite();
        let missing: Vec<_> = OPS.iter().filter(|op| !cases.iter().any(|c| c.op == **op)).collect();
        assert!(missing.is_empty(), "ops without a gradient check: {missing:?}");
    }

    fn cube_with_backward(factor: f64, power: i32) -> CheckFn {
        Box::new(move |t, v| {
            let y = t.value(v[0]).mapv(|x| x * x * x);
            Ok(t.custom(&[v[0]], y, Box::new(move |g, xs, _| vec![g * &xs[0].mapv(|x| factor * x.powi(power))])))
        })
    }

    #[test]
    fn the_checker_fails_on_a_wrong_backward() {
        let x = Gen::new(1).signed(&[2, 3], 0.2, 1.0);
        let checker = GradCheck::default();
        // The correct derivative of x^3 passes ...
        assert!(checker.run(cube_with_backward(3.0, 2), std::slice::from_ref(&x)).unwrap().passed());
        // ... a wrong factor, a wrong power, and a 0.1% error all fail.
        for (factor, power) in [(2.0, 2), (3.0, 1), (3.003, 2)] {
            let report = checker.run(cube_with_backward(factor, power), std::slice::from_ref(&x)).unwrap();
            assert!(!report.passed(), "a wrong backward ({factor} x^{power}) passed: {report}");
            assert_eq!(report.failures.len(), 6, "every element is wrong: {report}");
        }
    }

    #[test]
    fn the_checker_catches_a_gradient_sent_to_the_wrong_element() {
        // Backward reverses the gradient's order: a plain sum of outputs could not see this.
        let f: CheckFn = Box::new(|t, v| {
            let y = t.value(v[0]).mapv(|x| 2.0 * x);
            Ok(t.custom(
                &[v[0]],
                y,
                Box::new(|g, _, _| {
                    let mut r = g.mapv(|x| 2.0 * x);
                    r.as_slice_mut().unwrap().reverse();
                    vec![r]
                }),
            ))
        });
        let x = Gen::new(2).uniform(&[5], -1.0, 1.0);
        assert!(!GradCheck::default().run(f, &[x]).unwrap().passed());
    }
}
