//! Elementwise functions of two tensors with numpy-style broadcasting.
//!
//! Shapes are aligned at the trailing axis; a missing leading axis or an axis of length 1 is
//! stretched. In backward, the gradient of a broadcast operand is the output gradient *summed*
//! over every axis it was stretched along ([`reduce_to_shape`]), since each stretched element fed
//! every output position it was copied to.
//!
//! The backward written the plain way, every operand broadcast to the output's shape, multiplied
//! by its partial derivative and summed back down with `sum_axis`, is
//! [`binary_backward_reference`]: read it first. The recorded op computes the same numbers on
//! flat loops that recognise the common broadcast patterns (a bias over rows, a per-row scale, a
//! per-batch vector) and skip the expansion where they can; a test checks that the two agree.
//!
//! Broadcasting a bias `[3]` over the rows of `[2, 3]`; the bias's gradient is the output gradient
//! summed over the rows it was stretched along:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap());
//! let b = t.param(Tensor::from_shape_vec(vec![3], vec![10.0, 20.0, 30.0]).unwrap());
//! let y = t.add(x, b).unwrap();
//! assert_eq!(t.value(y).as_slice().unwrap(), &[11.0, 22.0, 33.0, 14.0, 25.0, 36.0]);
//! let z = t.mul(y, x).unwrap(); // z = (x + b) x: dz/db = x, dz/dx = 2x + b
//! let s = t.sum_all(z);
//! t.backward(s).unwrap();
//! assert_eq!(t.grad(b).unwrap().as_slice().unwrap(), &[5.0, 7.0, 9.0]); // column sums of x
//! assert_eq!(t.grad(x).unwrap().as_slice().unwrap(), &[12.0, 24.0, 36.0, 18.0, 30.0, 42.0]);
//! ```

use ndarray::{Axis, IxDyn, Zip};

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::kernels::{map1, map2, map2_cycle, map2_middle, map2_stretch, map3};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{row_major, Backward, Flat, GradSlots, Tape, Tensor, Var};

/// An elementwise function of two inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinaryKind {
    /// `a + b`: `da = g`, `db = g`.
    Add,
    /// `a - b`: `da = g`, `db = -g`.
    Sub,
    /// `a b`: `da = g b`, `db = g a`.
    Mul,
    /// `a / b`: `da = g / b`, `db = -g a / b^2`.
    Div,
    /// `min(a, b)`: the gradient goes to the smaller one (to `a` on ties).
    Minimum,
    /// `max(a, b)`: the gradient goes to the larger one (to `a` on ties).
    Maximum,
}

impl BinaryKind {
    /// The op's name, as errors and the profiler show it.
    pub(crate) fn name(self) -> &'static str {
        match self {
            BinaryKind::Add => "add",
            BinaryKind::Sub => "sub",
            BinaryKind::Mul => "mul",
            BinaryKind::Div => "div",
            BinaryKind::Minimum => "minimum",
            BinaryKind::Maximum => "maximum",
        }
    }
}

/// How an operand's elements map onto the (row-major) output's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pattern {
    /// Same shape as the output: element `i` is output `i`.
    Full,
    /// Broadcast over leading axes (e.g. a bias `[D]` against `[N, D]`): element `i % len`.
    Cycle,
    /// Broadcast over trailing axes (e.g. `[E, H, 1]` against `[E, H, dh]`): element `i / inner`.
    Stretch(usize),
    /// Broadcast over a block of middle axes (e.g. `[B, 1, D]` against `[B, H, D]`): with `mid`
    /// the stretched length and `inner` the length after it, element
    /// `(i / (mid inner)) inner + i % inner`.
    Middle { mid: usize, inner: usize },
    /// Anything else: handled by ndarray's general broadcasting.
    Other,
}

fn pattern(shape: &[usize], out: &[usize]) -> Pattern {
    let (n, total): (usize, usize) = (shape.iter().product(), out.iter().product());
    if n == total {
        return Pattern::Full;
    }
    let mut padded = vec![1; out.len() - shape.len()];
    padded.extend_from_slice(shape);
    // The axes where the operand differs from the output must form one block of ones.
    let Some(i) = (0..out.len()).find(|&k| padded[k] != out[k]) else { return Pattern::Full };
    let j = (0..out.len()).rev().find(|&k| padded[k] != out[k]).map_or(out.len(), |k| k + 1);
    if n == 0 || padded[i..j].iter().any(|&d| d != 1) {
        return Pattern::Other;
    }
    let (mid, inner) = (out[i..j].iter().product(), out[j..].iter().product());
    match (i, j == out.len()) {
        (0, _) => Pattern::Cycle,
        (_, true) => Pattern::Stretch(mid),
        _ => Pattern::Middle { mid, inner },
    }
}

/// `y = f(a, b)` with broadcasting, on the fastest loop the operands' patterns allow.
fn forward_kernel<T: Real>(a: &Tensor<T>, b: &Tensor<T>, y: &mut Tensor<T>, f: impl Fn(T, T) -> T + Sync) {
    let out = y.shape().to_vec();
    let (pa, pb) = (pattern(a.shape(), &out), pattern(b.shape(), &out));
    let (sa, sb) = (a.flat(), b.flat());
    let ys = y.flat_mut();
    match (pa, pb) {
        (Pattern::Full, Pattern::Full) => map2(sa, sb, ys, f),
        (Pattern::Full, Pattern::Cycle) => map2_cycle(sa, sb, ys, f),
        (Pattern::Cycle, Pattern::Full) => map2_cycle(sb, sa, ys, |q, p| f(p, q)),
        (Pattern::Full, Pattern::Stretch(inner)) => map2_stretch(sa, sb, inner, ys, f),
        (Pattern::Stretch(inner), Pattern::Full) => map2_stretch(sb, sa, inner, ys, |q, p| f(p, q)),
        (Pattern::Full, Pattern::Middle { mid, inner }) => map2_middle(sa, sb, mid, inner, ys, f),
        (Pattern::Middle { mid, inner }, Pattern::Full) => map2_middle(sb, sa, mid, inner, ys, |q, p| f(p, q)),
        _ => {
            let av = a.broadcast(IxDyn(&out)).expect("broadcast checked in forward");
            let bv = b.broadcast(IxDyn(&out)).expect("broadcast checked in forward");
            Zip::from(y).and(&av).and(&bv).for_each(|o, &x, &z| *o = f(x, z));
        }
    }
}

/// An operand's values at every output position, as one flat buffer (a copy unless `Full`).
fn expanded<'v, T: Real>(v: &'v Tensor<T>, out: &[usize], buf: &'v mut Vec<T>) -> &'v [T] {
    let vs = v.flat();
    match pattern(v.shape(), out) {
        Pattern::Full => vs,
        Pattern::Cycle => {
            buf.resize(out.iter().product(), T::zero());
            buf.chunks_exact_mut(vs.len()).for_each(|c| c.copy_from_slice(vs));
            buf
        }
        Pattern::Stretch(inner) => {
            buf.resize(out.iter().product(), T::zero());
            buf.chunks_exact_mut(inner).zip(vs).for_each(|(c, &x)| c.fill(x));
            buf
        }
        Pattern::Middle { mid, inner } => {
            buf.resize(out.iter().product(), T::zero());
            for (block, src) in buf.chunks_exact_mut(mid * inner).zip(vs.chunks_exact(inner)) {
                block.chunks_exact_mut(inner).for_each(|c| c.copy_from_slice(src));
            }
            buf
        }
        Pattern::Other => {
            buf.clear();
            buf.extend(v.broadcast(IxDyn(out)).expect("broadcast checked in forward").iter().copied());
            buf
        }
    }
}

/// The numpy broadcast of two shapes, or an error naming both.
pub fn broadcast_shape(op: &'static str, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let n = a.len().max(b.len());
    let mut out = vec![0; n];
    for i in 0..n {
        let da = if i + a.len() >= n { a[i + a.len() - n] } else { 1 };
        let db = if i + b.len() >= n { b[i + b.len() - n] } else { 1 };
        out[i] = match (da, db) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => {
                return Err(AutodiffError::Shape {
                    op,
                    lhs: a.to_vec(),
                    rhs: b.to_vec(),
                    reason: format!("axis {i} has lengths {da} and {db}; one must be 1 or both equal"),
                })
            }
        };
    }
    Ok(out)
}

/// Sums `g` down to `shape`: over leading axes `g` has and `shape` lacks, and over axes where
/// `shape` has length 1. The adjoint of broadcasting `shape` up to `g.shape()`.
pub fn reduce_to_shape<T: Real>(g: Tensor<T>, shape: &[usize]) -> Tensor<T> {
    if g.shape() == shape {
        return g;
    }
    // A caller's `g` may be a transposed or sliced array; the flat loops need it row-major.
    let g = row_major(g);
    match reduce_flat(g.flat(), g.shape(), shape) {
        Some(r) => r,
        None => sum_to_shape(g, shape),
    }
}

/// [`reduce_to_shape`] of the row-major values `gs` of shape `out`, for the broadcast patterns
/// that sum runs of a flat slice (`None` for the others, and when nothing is summed).
fn reduce_flat<T: Real>(gs: &[T], out: &[usize], shape: &[usize]) -> Option<Tensor<T>> {
    let n: usize = shape.iter().product();
    let reduced = match pattern(shape, out) {
        Pattern::Cycle => {
            // Sum the repetitions in order: row after row.
            let mut out = vec![T::zero(); n];
            for row in gs.chunks_exact(n) {
                out.iter_mut().zip(row).for_each(|(o, &v)| *o += v);
            }
            out
        }
        Pattern::Stretch(inner) => gs.chunks_exact(inner).map(|c| c.iter().copied().sum()).collect(),
        Pattern::Middle { mid, inner } => {
            let mut out = vec![T::zero(); n];
            for (o, block) in out.chunks_exact_mut(inner).zip(gs.chunks_exact(mid * inner)) {
                for row in block.chunks_exact(inner) {
                    o.iter_mut().zip(row).for_each(|(o, &v)| *o += v);
                }
            }
            out
        }
        Pattern::Full | Pattern::Other => return None,
    };
    Some(Tensor::from_shape_vec(shape.to_vec(), reduced).expect("n elements"))
}

/// The backward of `kind` in plain tensor form: with `A` and `B` the operands broadcast to the
/// output's shape, `dA = sum_to_shape(G * d(a op b)/da)` and likewise for `dB`, where summing a
/// broadcast axis away (`sum_axis`) is the adjoint of stretching it. Returns `(dA, dB)`.
///
/// It is the definition the recorded op's backward is tested against; that one takes the same
/// products and sums on flat loops, so the two agree to rounding (the sums may run in another
/// order).
///
/// ```
/// use mmdegat::autodiff::ops::binary::{binary_backward_reference, BinaryKind};
/// use mmdegat::autodiff::Tensor;
/// let x = Tensor::from_shape_vec(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
/// let w = Tensor::from_shape_vec(vec![2], vec![10.0, 100.0]).unwrap(); // stretched over the rows
/// let (dx, dw) = binary_backward_reference(BinaryKind::Mul, &x, &w, &Tensor::ones(vec![2, 2])).unwrap();
/// assert_eq!(dx.as_slice().unwrap(), &[10.0, 100.0, 10.0, 100.0]); // w at every position
/// assert_eq!(dw.as_slice().unwrap(), &[4.0, 6.0]); // x summed over the rows w was copied to
/// ```
pub fn binary_backward_reference<T: Real>(
    kind: BinaryKind,
    a: &Tensor<T>,
    b: &Tensor<T>,
    g: &Tensor<T>,
) -> Result<(Tensor<T>, Tensor<T>)> {
    let out = broadcast_shape(kind.name(), a.shape(), b.shape())?;
    super::check_output_grad("binary_backward_reference", &out, g.shape())?;
    let ea = a.broadcast(IxDyn(&out)).expect("broadcast shape checked").to_owned();
    let eb = b.broadcast(IxDyn(&out)).expect("broadcast shape checked").to_owned();
    let (zero, one) = (T::zero(), T::one());
    // Where the gradient goes for min and max: to `a` on ties, as in the forward's choice.
    let pick = |a_wins: &dyn Fn(T, T) -> bool| {
        let mask = Zip::from(&ea).and(&eb).map_collect(|&p, &q| if a_wins(p, q) { one } else { zero });
        (g * &mask, g * &mask.mapv(|m| one - m))
    };
    let (da, db) = match kind {
        BinaryKind::Add => (g.clone(), g.clone()),
        BinaryKind::Sub => (g.clone(), g.mapv(|v| -v)),
        BinaryKind::Mul => (g * &eb, g * &ea),
        BinaryKind::Div => (g / &eb, Zip::from(g).and(&ea).and(&eb).map_collect(|&gv, &p, &q| -gv * p / (q * q))),
        BinaryKind::Minimum => pick(&|p, q| p <= q),
        BinaryKind::Maximum => pick(&|p, q| p >= q),
    };
    Ok((sum_to_shape(da, a.shape()), sum_to_shape(db, b.shape())))
}

/// `g` summed over the axes broadcasting stretched to reach it from `shape`: the leading axes
/// `shape` lacks, then every axis where `shape` has length 1.
fn sum_to_shape<T: Real>(g: Tensor<T>, shape: &[usize]) -> Tensor<T> {
    let mut r = g;
    while r.ndim() > shape.len() {
        r = r.sum_axis(Axis(0));
    }
    for (i, &s) in shape.iter().enumerate() {
        if s == 1 && r.shape()[i] != 1 {
            r = r.sum_axis(Axis(i)).insert_axis(Axis(i));
        }
    }
    r.as_standard_layout().into_owned()
}

/// Writes one operand's gradient contribution from the expanded operands `(a, b)`.
type GradKernel<'k, T> = dyn Fn(&[T], &[T], &mut [T]) + 'k;

/// A recorded elementwise function of two inputs: backward reads the inputs' values.
pub(crate) struct Binary {
    a: Var,
    b: Var,
    kind: BinaryKind,
}

impl<T: Real> Backward<T> for Binary {
    fn name(&self) -> &'static str {
        self.kind.name()
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.a, self.b]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let Binary { a, b, kind } = *self;
        let out = g.shape().to_vec();
        let gs = g.flat();
        let (sa, sb) = (acc.value(a).shape().to_vec(), acc.value(b).shape().to_vec());
        let (zero, one) = (T::zero(), T::one());
        // d(a op b)/da as a function of (a, b, g), and likewise for b.
        // `uses` says which operands the kernel reads: only those are expanded to the output's size
        // (a broadcast operand it does not read would be copied for nothing).
        let grad = |acc: &mut GradSlots<'_, T>, v: Var, shape: &[usize], uses: (bool, bool), f: &GradKernel<'_, T>| {
            if acc.wants(v) {
                let mut d = acc.overwritten(&out);
                let (mut ba, mut bb) = (Vec::new(), Vec::new());
                let ea: &[T] = if uses.0 { expanded(acc.value(a), &out, &mut ba) } else { &[] };
                let eb: &[T] = if uses.1 { expanded(acc.value(b), &out, &mut bb) } else { &[] };
                f(ea, eb, d.flat_mut());
                let d = reduce_to_shape(d, shape);
                acc.add(v, d);
            }
        };
        match kind {
            BinaryKind::Add | BinaryKind::Sub => {
                // Constant derivatives: no operand values needed.
                let sign = if kind == BinaryKind::Add { one } else { -one };
                for (v, shape, s) in [(a, &sa, one), (b, &sb, sign)] {
                    if acc.wants(v) {
                        // With the sign +1 a broadcast operand's gradient is `g` summed down to
                        // its shape, read in place (`g * 1` would be a copy of the same bits).
                        if s == one && shape[..] != out[..] {
                            if let Some(r) = reduce_flat(gs, &out, shape) {
                                acc.add(v, r);
                                continue;
                            }
                        }
                        let mut d = acc.overwritten(&out);
                        map1(gs, d.flat_mut(), move |gv| gv * s);
                        acc.add(v, reduce_to_shape(d, shape));
                    }
                }
            }
            BinaryKind::Mul => {
                // `g` times the other operand, read through its broadcast pattern instead of
                // expanded to the output's size first.
                let times = |acc: &mut GradSlots<'_, T>, v: Var, other: Var, shape: &[usize]| {
                    if acc.wants(v) {
                        let mut d = acc.overwritten(&out);
                        forward_kernel(g, acc.value(other), &mut d, |gv, q| gv * q);
                        acc.add(v, reduce_to_shape(d, shape));
                    }
                };
                times(acc, a, b, &sa);
                times(acc, b, a, &sb);
            }
            BinaryKind::Div => {
                if acc.wants(a) {
                    let mut d = acc.overwritten(&out);
                    forward_kernel(g, acc.value(b), &mut d, |gv, q| gv / q);
                    acc.add(a, reduce_to_shape(d, &sa));
                }
                grad(acc, b, &sb, (true, true), &|ea, eb, d| map3(ea, eb, gs, d, |p, q, gv| -gv * p / (q * q)));
            }
            BinaryKind::Minimum => {
                grad(acc, a, &sa, (true, true), &|ea, eb, d| {
                    map3(ea, eb, gs, d, move |p, q, gv| if p <= q { gv } else { zero })
                });
                grad(acc, b, &sb, (true, true), &|ea, eb, d| {
                    map3(ea, eb, gs, d, move |p, q, gv| if p <= q { zero } else { gv })
                });
            }
            BinaryKind::Maximum => {
                grad(acc, a, &sa, (true, true), &|ea, eb, d| {
                    map3(ea, eb, gs, d, move |p, q, gv| if p >= q { gv } else { zero })
                });
                grad(acc, b, &sb, (true, true), &|ea, eb, d| {
                    map3(ea, eb, gs, d, move |p, q, gv| if p >= q { zero } else { gv })
                });
            }
        }
    }
}

impl<T: Real> Tape<T> {
    fn binary(&mut self, a: Var, b: Var, kind: BinaryKind) -> Result<Var> {
        let shape = broadcast_shape(kind.name(), self.shape(a), self.shape(b))?;
        let mut y = self.overwritten(&shape);
        let (av, bv) = (self.value(a), self.value(b));
        match kind {
            BinaryKind::Add => forward_kernel(av, bv, &mut y, |p, q| p + q),
            BinaryKind::Sub => forward_kernel(av, bv, &mut y, |p, q| p - q),
            BinaryKind::Mul => forward_kernel(av, bv, &mut y, |p, q| p * q),
            BinaryKind::Div => forward_kernel(av, bv, &mut y, |p, q| p / q),
            BinaryKind::Minimum => forward_kernel(av, bv, &mut y, |p, q| if p <= q { p } else { q }),
            BinaryKind::Maximum => forward_kernel(av, bv, &mut y, |p, q| if p >= q { p } else { q }),
        }
        Ok(self.push(y, &[a, b], Binary { a, b, kind }))
    }

    /// `a + b` (broadcasting).
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryKind::Add)
    }
    /// `a - b` (broadcasting).
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryKind::Sub)
    }
    /// `a * b` elementwise (broadcasting).
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryKind::Mul)
    }
    /// `a / b` elementwise (broadcasting).
    pub fn div(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryKind::Div)
    }
    /// Elementwise minimum (broadcasting), as in PPO's `min(r A, clip(r) A)`.
    pub fn minimum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryKind::Minimum)
    }
    /// Elementwise maximum (broadcasting).
    pub fn maximum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryKind::Maximum)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    #[test]
    fn broadcast_shapes_follow_numpy() {
        assert_eq!(broadcast_shape("t", &[3, 1, 4], &[5, 1]).unwrap(), vec![3, 5, 4]);
        assert_eq!(broadcast_shape("t", &[], &[2, 2]).unwrap(), vec![2, 2]);
        assert_eq!(pattern(&[4], &[3, 4]), Pattern::Cycle);
        assert_eq!(pattern(&[3, 1], &[3, 4]), Pattern::Stretch(4));
        assert_eq!(pattern(&[2, 1, 1, 5], &[2, 3, 4, 5]), Pattern::Middle { mid: 12, inner: 5 });
        assert_eq!(pattern(&[3, 1, 4], &[3, 5, 4]), Pattern::Middle { mid: 5, inner: 4 });
        assert_eq!(pattern(&[1, 5, 1], &[3, 5, 4]), Pattern::Other);
        let msg = broadcast_shape("add", &[3, 4], &[5]).unwrap_err().to_string();
        assert!(msg.contains("add") && msg.contains("[3, 4]") && msg.contains("[5]"), "{msg}");
    }

    #[test]
    fn forward_matches_ndarray_broadcasting() {
        let mut g = Gen::new(5);
        let (a, b) = (g.uniform(&[3, 1, 4], -1.0, 1.0), g.uniform(&[5, 1], 0.5, 1.0));
        let mut tape = Tape::new();
        let (ai, bi) = (tape.constant(a.clone()), tape.constant(b.clone()));
        let y = tape.div(ai, bi).unwrap();
        assert_eq!(tape.value(y), &(&a / &b));
        let m = tape.maximum(ai, bi).unwrap();
        let want = ndarray::Zip::from(&a.broadcast(vec![3, 5, 4]).unwrap())
            .and(&b.broadcast(vec![3, 5, 4]).unwrap())
            .map_collect(|&x, &y| x.max(y));
        assert_eq!(tape.value(m), &want);
    }

    #[test]
    fn backward_matches_the_plain_reference_on_every_broadcast_pattern() {
        let mut gen = Gen::new(21);
        // Same shapes, a bias over rows (Cycle), a per-row scale (Stretch), a per-batch vector
        // (Middle), a general broadcast on both sides (Other), and each with the operands swapped.
        let cases: [(&[usize], &[usize]); 6] = [
            (&[3, 4], &[3, 4]),
            (&[5, 4], &[4]),
            (&[6, 3], &[6, 1]),
            (&[2, 3, 4], &[2, 1, 4]),
            (&[3, 1, 4], &[5, 1]),
            (&[2, 3, 4, 5], &[2, 1, 1, 5]),
        ];
        let kinds = [
            BinaryKind::Add,
            BinaryKind::Sub,
            BinaryKind::Mul,
            BinaryKind::Div,
            BinaryKind::Minimum,
            BinaryKind::Maximum,
        ];
        for (sa, sb) in cases.iter().flat_map(|&(p, q)| [(p, q), (q, p)]) {
            // Positive operands keep `div` away from 0; ties for min/max come from rounding to
            // a coarse grid.
            let round = |t: Tensor<f64>| t.mapv(|v| (v * 4.0).round() / 4.0);
            let (a, b) = (round(gen.uniform(sa, 0.5, 2.0)), round(gen.uniform(sb, 0.5, 2.0)));
            let out = broadcast_shape("t", sa, sb).unwrap();
            let g = gen.uniform(&out, -1.0, 1.0);
            for kind in kinds {
                let mut tape = Tape::new();
                let (ai, bi) = (tape.param(a.clone()), tape.param(b.clone()));
                let y = tape.binary(ai, bi, kind).unwrap();
                tape.backward_with(y, g.clone()).unwrap();
                let (ra, rb) = binary_backward_reference(kind, &a, &b, &g).unwrap();
                for (fast, reference, name) in [(tape.grad(ai).unwrap(), &ra, "a"), (tape.grad(bi).unwrap(), &rb, "b")]
                {
                    assert_eq!(fast.shape(), reference.shape());
                    let diff = fast.iter().zip(reference).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
                    assert!(diff < 1e-12, "{kind:?} {sa:?} {sb:?} d{name}: {diff}");
                }
            }
        }
        let (a, b) = (Tensor::<f64>::zeros(vec![2, 3]), Tensor::zeros(vec![3]));
        assert!(binary_backward_reference(BinaryKind::Add, &a, &b, &Tensor::zeros(vec![3])).is_err());
    }

    #[test]
    fn reduce_to_shape_is_the_adjoint_of_broadcasting() {
        let g = Tensor::from_shape_fn(vec![2, 3, 4], |d| (d[0] * 12 + d[1] * 4 + d[2]) as f64);
        let r = reduce_to_shape(g.clone(), &[3, 1]);
        assert_eq!(r.shape(), &[3, 1]);
        let want: f64 = (0..2).flat_map(|i| (0..4).map(move |k| (i, k))).map(|(i, k)| g[[i, 1, k]]).sum();
        assert_eq!(r[[1, 0]], want);
        // A transposed (column-major) gradient from a caller sums the same as its row-major copy.
        let t = Tensor::from_shape_fn(vec![4, 3], |d| (d[0] * 3 + d[1]) as f64).reversed_axes();
        assert!(!t.is_standard_layout());
        assert_eq!(reduce_to_shape(t.clone(), &[1, 4]), reduce_to_shape(t.as_standard_layout().into_owned(), &[1, 4]));
    }
}
