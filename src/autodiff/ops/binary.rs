//! Elementwise functions of two tensors with numpy-style broadcasting.
//!
//! Shapes are aligned at the trailing axis; a missing leading axis or an axis of length 1 is
//! stretched. In backward, the gradient of a broadcast operand is the output gradient *summed*
//! over every axis it was stretched along ([`reduce_to_shape`]), since each stretched element fed
//! every output position it was copied to.
//!
//! Each function is one unit, a type implementing [`BinaryOp`]: its name, its definition `f(a, b)`
//! with the partial derivatives `df/da` and `df/db`, and the fast forms of `g df/da` and `g df/db`
//! the backward loops compute, with what each reads. One recorded op (`Binary`) runs any unit.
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

/// What one partial's fast form reads besides the output gradient `g`: the backward passes only
/// those values through its loop, and expands a broadcast operand to the output's size only when
/// the loop reads it elementwise with the other.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Partial {
    /// Exactly `g` (`a + b`): a broadcast operand's gradient is `g` summed down, read in place.
    Pass,
    /// A function of `g` alone (`-g` for the `b` of `a - b`).
    G,
    /// A function of `g` and the other operand (`g b` for the `a` of `a b`), which is read
    /// through its broadcast pattern rather than expanded.
    Other,
    /// A function of `g` and both operands.
    Both,
}

/// One elementwise function of two inputs, kept as a unit: its name, its definition and the
/// fast forms of its gradients.
///
/// ```
/// use mmdegat::autodiff::ops::binary::{BinaryOp, Div};
/// assert_eq!(Div.f(3.0f64, 2.0), 1.5);
/// assert_eq!(Div.dfdb(3.0f64, 2.0), -0.75); // -a / b^2
/// ```
pub trait BinaryOp<T: Real>: Copy + Send + Sync + 'static {
    /// The op's name, as errors, the profiler and the gradient checks show it.
    const NAME: &'static str;
    /// What [`BinaryOp::grad_a`] and [`BinaryOp::grad_b`] read.
    const READS: [Partial; 2];
    /// The definition, `f(a, b)` (also what the forward loop computes).
    fn f(self, a: T, b: T) -> T;
    /// The definition of `df/da`; at a tie of min or max, the side the forward chose.
    fn dfda(self, a: T, b: T) -> T;
    /// The definition of `df/db`.
    fn dfdb(self, a: T, b: T) -> T;
    /// `g df/da` as the backward loop computes it (values it does not read are passed as 0).
    fn grad_a(self, a: T, b: T, g: T) -> T;
    /// `g df/db` as the backward loop computes it.
    fn grad_b(self, a: T, b: T, g: T) -> T;
}

/// `a + b`: `da = g`, `db = g`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Add;

impl<T: Real> BinaryOp<T> for Add {
    const NAME: &'static str = "add";
    const READS: [Partial; 2] = [Partial::Pass, Partial::Pass];
    fn f(self, a: T, b: T) -> T {
        a + b
    }
    fn dfda(self, _a: T, _b: T) -> T {
        T::one()
    }
    fn dfdb(self, _a: T, _b: T) -> T {
        T::one()
    }
    fn grad_a(self, _a: T, _b: T, g: T) -> T {
        g
    }
    fn grad_b(self, _a: T, _b: T, g: T) -> T {
        g
    }
}

/// `a - b`: `da = g`, `db = -g`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sub;

impl<T: Real> BinaryOp<T> for Sub {
    const NAME: &'static str = "sub";
    const READS: [Partial; 2] = [Partial::Pass, Partial::G];
    fn f(self, a: T, b: T) -> T {
        a - b
    }
    fn dfda(self, _a: T, _b: T) -> T {
        T::one()
    }
    fn dfdb(self, _a: T, _b: T) -> T {
        -T::one()
    }
    fn grad_a(self, _a: T, _b: T, g: T) -> T {
        g
    }
    fn grad_b(self, _a: T, _b: T, g: T) -> T {
        -g
    }
}

/// `a b`: `da = g b`, `db = g a`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mul;

impl<T: Real> BinaryOp<T> for Mul {
    const NAME: &'static str = "mul";
    const READS: [Partial; 2] = [Partial::Other, Partial::Other];
    fn f(self, a: T, b: T) -> T {
        a * b
    }
    fn dfda(self, _a: T, b: T) -> T {
        b
    }
    fn dfdb(self, a: T, _b: T) -> T {
        a
    }
    fn grad_a(self, _a: T, b: T, g: T) -> T {
        g * b
    }
    fn grad_b(self, a: T, _b: T, g: T) -> T {
        g * a
    }
}

/// `a / b`: `da = g / b`, `db = -g a / b^2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Div;

impl<T: Real> BinaryOp<T> for Div {
    const NAME: &'static str = "div";
    const READS: [Partial; 2] = [Partial::Other, Partial::Both];
    fn f(self, a: T, b: T) -> T {
        a / b
    }
    fn dfda(self, _a: T, b: T) -> T {
        T::one() / b
    }
    fn dfdb(self, a: T, b: T) -> T {
        -a / (b * b)
    }
    fn grad_a(self, _a: T, b: T, g: T) -> T {
        g / b
    }
    fn grad_b(self, a: T, b: T, g: T) -> T {
        -g * a / (b * b)
    }
}

/// `min(a, b)`: the gradient goes to the smaller one (to `a` on ties).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Minimum;

impl<T: Real> BinaryOp<T> for Minimum {
    const NAME: &'static str = "minimum";
    const READS: [Partial; 2] = [Partial::Both, Partial::Both];
    fn f(self, a: T, b: T) -> T {
        if a <= b {
            a
        } else {
            b
        }
    }
    fn dfda(self, a: T, b: T) -> T {
        if a <= b {
            T::one()
        } else {
            T::zero()
        }
    }
    fn dfdb(self, a: T, b: T) -> T {
        T::one() - self.dfda(a, b)
    }
    fn grad_a(self, a: T, b: T, g: T) -> T {
        if a <= b {
            g
        } else {
            T::zero()
        }
    }
    fn grad_b(self, a: T, b: T, g: T) -> T {
        if a <= b {
            T::zero()
        } else {
            g
        }
    }
}

/// `max(a, b)`: the gradient goes to the larger one (to `a` on ties).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Maximum;

impl<T: Real> BinaryOp<T> for Maximum {
    const NAME: &'static str = "maximum";
    const READS: [Partial; 2] = [Partial::Both, Partial::Both];
    fn f(self, a: T, b: T) -> T {
        if a >= b {
            a
        } else {
            b
        }
    }
    fn dfda(self, a: T, b: T) -> T {
        if a >= b {
            T::one()
        } else {
            T::zero()
        }
    }
    fn dfdb(self, a: T, b: T) -> T {
        T::one() - self.dfda(a, b)
    }
    fn grad_a(self, a: T, b: T, g: T) -> T {
        if a >= b {
            g
        } else {
            T::zero()
        }
    }
    fn grad_b(self, a: T, b: T, g: T) -> T {
        if a >= b {
            T::zero()
        } else {
            g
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

/// The backward of `op` in plain tensor form: with `A` and `B` the operands broadcast to the
/// output's shape, `dA = sum_to_shape(G * df/da(A, B))` and likewise for `dB`, where summing a
/// broadcast axis away (`sum_axis`) is the adjoint of stretching it. Returns `(dA, dB)`.
///
/// It is the definition the recorded op's backward is tested against; that one computes the
/// op's fast gradient forms on flat loops, so the two agree to rounding (the sums may run in
/// another order).
///
/// ```
/// use mmdegat::autodiff::ops::binary::{binary_backward_reference, Mul};
/// use mmdegat::autodiff::Tensor;
/// let x = Tensor::from_shape_vec(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
/// let w = Tensor::from_shape_vec(vec![2], vec![10.0, 100.0]).unwrap(); // stretched over the rows
/// let (dx, dw) = binary_backward_reference(Mul, &x, &w, &Tensor::ones(vec![2, 2])).unwrap();
/// assert_eq!(dx.as_slice().unwrap(), &[10.0, 100.0, 10.0, 100.0]); // w at every position
/// assert_eq!(dw.as_slice().unwrap(), &[4.0, 6.0]); // x summed over the rows w was copied to
/// ```
pub fn binary_backward_reference<T: Real, O: BinaryOp<T>>(
    op: O,
    a: &Tensor<T>,
    b: &Tensor<T>,
    g: &Tensor<T>,
) -> Result<(Tensor<T>, Tensor<T>)> {
    let out = broadcast_shape(O::NAME, a.shape(), b.shape())?;
    super::check_output_grad("binary_backward_reference", &out, g.shape())?;
    let ea = a.broadcast(IxDyn(&out)).expect("broadcast shape checked");
    let eb = b.broadcast(IxDyn(&out)).expect("broadcast shape checked");
    let da = Zip::from(g).and(&ea).and(&eb).map_collect(|&gv, &p, &q| gv * op.dfda(p, q));
    let db = Zip::from(g).and(&ea).and(&eb).map_collect(|&gv, &p, &q| gv * op.dfdb(p, q));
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

/// A recorded elementwise function of two inputs: backward reads the inputs' values.
pub(crate) struct Binary<O> {
    a: Var,
    b: Var,
    op: O,
}

impl<T: Real, O: BinaryOp<T>> Backward<T> for Binary<O> {
    fn name(&self) -> &'static str {
        O::NAME
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.a, self.b]
    }

    /// `da += g df/da`, then `db += g df/db` (in this order: `a` and `b` may be one variable).
    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let Binary { a, b, op } = *self;
        if acc.wants(a) {
            let da = operand_grad(acc, (a, b), true, g, O::READS[0], move |p, q, gv| op.grad_a(p, q, gv));
            acc.add(a, da);
        }
        if acc.wants(b) {
            let db = operand_grad(acc, (a, b), false, g, O::READS[1], move |p, q, gv| op.grad_b(p, q, gv));
            acc.add(b, db);
        }
    }
}

/// One operand's gradient, `grad(a, b, g)` at every output position summed down to the operand's
/// shape; `of_a` says which operand, `reads` what `grad` reads.
fn operand_grad<T: Real>(
    acc: &mut GradSlots<'_, T>,
    (a, b): (Var, Var),
    of_a: bool,
    g: &Tensor<T>,
    reads: Partial,
    grad: impl Fn(T, T, T) -> T + Sync,
) -> Tensor<T> {
    let (v, other) = if of_a { (a, b) } else { (b, a) };
    let (out, shape) = (g.shape().to_vec(), acc.value(v).shape().to_vec());
    let (gs, zero) = (g.flat(), T::zero());
    let d = match reads {
        Partial::Pass | Partial::G => {
            // A broadcast operand whose gradient is `g` itself is `g` summed down to its shape,
            // read in place (a copy of `g` first would hold the same bits).
            if reads == Partial::Pass && shape != out {
                if let Some(r) = reduce_flat(gs, &out, &shape) {
                    return r;
                }
            }
            let mut d = acc.overwritten(&out);
            map1(gs, d.flat_mut(), move |gv| grad(zero, zero, gv));
            d
        }
        Partial::Other => {
            // `g` with the other operand, read through its broadcast pattern instead of expanded
            // to the output's size first.
            let mut d = acc.overwritten(&out);
            if of_a {
                forward_kernel(g, acc.value(other), &mut d, move |gv, q| grad(zero, q, gv));
            } else {
                forward_kernel(g, acc.value(other), &mut d, move |gv, p| grad(p, zero, gv));
            }
            d
        }
        Partial::Both => {
            let mut d = acc.overwritten(&out);
            let (mut ba, mut bb) = (Vec::new(), Vec::new());
            let ea = expanded(acc.value(a), &out, &mut ba);
            let eb = expanded(acc.value(b), &out, &mut bb);
            map3(ea, eb, gs, d.flat_mut(), grad);
            d
        }
    };
    reduce_to_shape(d, &shape)
}

impl<T: Real> Tape<T> {
    /// `op` applied elementwise to `a` and `b` (broadcasting): the one recorded op behind every
    /// method below, and open to a caller's own [`BinaryOp`].
    pub fn binary<O: BinaryOp<T>>(&mut self, a: Var, b: Var, op: O) -> Result<Var> {
        let shape = broadcast_shape(O::NAME, self.shape(a), self.shape(b))?;
        let mut y = self.overwritten(&shape);
        forward_kernel(self.value(a), self.value(b), &mut y, move |p, q| op.f(p, q));
        Ok(self.push(y, &[a, b], Binary { a, b, op }))
    }

    /// `a + b` (broadcasting).
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, Add)
    }
    /// `a - b` (broadcasting).
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, Sub)
    }
    /// `a * b` elementwise (broadcasting).
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, Mul)
    }
    /// `a / b` elementwise (broadcasting).
    pub fn div(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, Div)
    }
    /// Elementwise minimum (broadcasting), as in PPO's `min(r A, clip(r) A)`.
    pub fn minimum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, Minimum)
    }
    /// Elementwise maximum (broadcasting).
    pub fn maximum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, Maximum)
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

    /// The recorded op's gradients against [`binary_backward_reference`] for one op.
    fn assert_matches_reference<O: BinaryOp<f64>>(op: O, a: &Tensor<f64>, b: &Tensor<f64>, g: &Tensor<f64>) {
        let mut tape = Tape::new();
        let (ai, bi) = (tape.param(a.clone()), tape.param(b.clone()));
        let y = tape.binary(ai, bi, op).unwrap();
        tape.backward_with(y, g.clone()).unwrap();
        let (ra, rb) = binary_backward_reference(op, a, b, g).unwrap();
        for (fast, reference, name) in [(tape.grad(ai).unwrap(), &ra, "a"), (tape.grad(bi).unwrap(), &rb, "b")] {
            assert_eq!(fast.shape(), reference.shape());
            let diff = fast.iter().zip(reference).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
            assert!(diff < 1e-12, "{} {:?} {:?} d{name}: {diff}", O::NAME, a.shape(), b.shape());
        }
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
        for (sa, sb) in cases.iter().flat_map(|&(p, q)| [(p, q), (q, p)]) {
            // Positive operands keep `div` away from 0; ties for min/max come from rounding to
            // a coarse grid.
            let round = |t: Tensor<f64>| t.mapv(|v| (v * 4.0).round() / 4.0);
            let (a, b) = (round(gen.uniform(sa, 0.5, 2.0)), round(gen.uniform(sb, 0.5, 2.0)));
            let out = broadcast_shape("t", sa, sb).unwrap();
            let g = gen.uniform(&out, -1.0, 1.0);
            assert_matches_reference(Add, &a, &b, &g);
            assert_matches_reference(Sub, &a, &b, &g);
            assert_matches_reference(Mul, &a, &b, &g);
            assert_matches_reference(Div, &a, &b, &g);
            assert_matches_reference(Minimum, &a, &b, &g);
            assert_matches_reference(Maximum, &a, &b, &g);
        }
        let (a, b) = (Tensor::<f64>::zeros(vec![2, 3]), Tensor::zeros(vec![3]));
        assert!(binary_backward_reference(Add, &a, &b, &Tensor::zeros(vec![3])).is_err());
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
