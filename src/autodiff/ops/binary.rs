//! Elementwise functions of two tensors with numpy-style broadcasting.
//!
//! Shapes are aligned at the trailing axis; a missing leading axis or an axis of length 1 is
//! stretched. In backward, the gradient of a broadcast operand is the output gradient *summed*
//! over every axis it was stretched along ([`reduce_to_shape`]), since each stretched element fed
//! every output position it was copied to.

use ndarray::{Axis, IxDyn, Zip};

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Grads, Op, Tape, Tensor, Var};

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
    fn name(self) -> &'static str {
        match self {
            BinaryKind::Add => "add",
            BinaryKind::Sub => "sub",
            BinaryKind::Mul => "mul",
            BinaryKind::Div => "div",
            BinaryKind::Minimum => "minimum",
            BinaryKind::Maximum => "maximum",
        }
    }

    #[inline]
    fn f<T: Real>(self, a: T, b: T) -> T {
        match self {
            BinaryKind::Add => a + b,
            BinaryKind::Sub => a - b,
            BinaryKind::Mul => a * b,
            BinaryKind::Div => a / b,
            BinaryKind::Minimum => {
                if a <= b {
                    a
                } else {
                    b
                }
            }
            BinaryKind::Maximum => {
                if a >= b {
                    a
                } else {
                    b
                }
            }
        }
    }

    /// `(dy/da, dy/db)` at `(a, b)`.
    #[inline]
    fn df<T: Real>(self, a: T, b: T) -> (T, T) {
        let (zero, one) = (T::zero(), T::one());
        match self {
            BinaryKind::Add => (one, one),
            BinaryKind::Sub => (one, -one),
            BinaryKind::Mul => (b, a),
            BinaryKind::Div => (one / b, -a / (b * b)),
            BinaryKind::Minimum => {
                if a <= b {
                    (one, zero)
                } else {
                    (zero, one)
                }
            }
            BinaryKind::Maximum => {
                if a >= b {
                    (one, zero)
                } else {
                    (zero, one)
                }
            }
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
    let mut r = g;
    while r.ndim() > shape.len() {
        r = r.sum_axis(Axis(0));
    }
    for (i, &s) in shape.iter().enumerate() {
        if s == 1 && r.shape()[i] != 1 {
            r = r.sum_axis(Axis(i)).insert_axis(Axis(i));
        }
    }
    r
}

pub(crate) fn backward<T: Real>(acc: &mut Grads<'_, T>, a: Var, b: Var, kind: BinaryKind, g: &Tensor<T>) {
    let shape = g.shape().to_vec();
    let mut da = if acc.wants(a) { Some(acc.zeros(&shape)) } else { None };
    let mut db = if acc.wants(b) { Some(acc.zeros(&shape)) } else { None };
    let (av, bv) = (acc.value(a), acc.value(b));
    let (sa, sb) = (av.shape().to_vec(), bv.shape().to_vec());
    let ab = av.broadcast(IxDyn(&shape)).expect("broadcast checked in forward");
    let bb = bv.broadcast(IxDyn(&shape)).expect("broadcast checked in forward");
    match (&mut da, &mut db) {
        (Some(da), Some(db)) => Zip::from(da).and(&mut *db).and(&ab).and(&bb).and(g).for_each(|da, db, &x, &y, &gv| {
            let (fa, fb) = kind.df(x, y);
            *da = gv * fa;
            *db = gv * fb;
        }),
        (Some(da), None) => Zip::from(da).and(&ab).and(&bb).and(g).for_each(|da, &x, &y, &gv| {
            *da = gv * kind.df(x, y).0;
        }),
        (None, Some(db)) => Zip::from(db).and(&ab).and(&bb).and(g).for_each(|db, &x, &y, &gv| {
            *db = gv * kind.df(x, y).1;
        }),
        (None, None) => {}
    }
    if let Some(da) = da {
        acc.add(a, reduce_to_shape(da, &sa));
    }
    if let Some(db) = db {
        acc.add(b, reduce_to_shape(db, &sb));
    }
}

impl<T: Real> Tape<T> {
    fn binary(&mut self, a: Var, b: Var, kind: BinaryKind) -> Result<Var> {
        let shape = broadcast_shape(kind.name(), self.shape(a), self.shape(b))?;
        let mut y = self.zeros(&shape);
        {
            let av = self.value(a).broadcast(IxDyn(&shape)).expect("checked above");
            let bv = self.value(b).broadcast(IxDyn(&shape)).expect("checked above");
            Zip::from(&mut y).and(&av).and(&bv).for_each(|o, &x, &z| *o = kind.f(x, z));
        }
        Ok(self.push(y, &[a, b], Op::Binary { a, b, kind }))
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
    fn reduce_to_shape_is_the_adjoint_of_broadcasting() {
        let g = Tensor::from_shape_fn(vec![2, 3, 4], |d| (d[0] * 12 + d[1] * 4 + d[2]) as f64);
        let r = reduce_to_shape(g.clone(), &[3, 1]);
        assert_eq!(r.shape(), &[3, 1]);
        let want: f64 = (0..2).flat_map(|i| (0..4).map(move |k| (i, k))).map(|(i, k)| g[[i, 1, k]]).sum();
        assert_eq!(r[[1, 0]], want);
    }
}
