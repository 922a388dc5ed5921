//! Row gathers and scatters by an index vector: the message-passing primitives of graph layers.
//!
//! - `index_select(x, idx)`: `y[e] = x[idx[e]]` (rows). Backward scatters: `dx[idx[e]] += g[e]`.
//! - `scatter_add(x, idx, num)`: `y[s] = sum_{e: idx[e] = s} x[e]`, a *segment sum* into `num`
//!   rows (rows nobody points to stay zero). Backward gathers: `dx[e] = g[idx[e]]`.
//!
//! The two are each other's adjoint. Rows are everything after axis 0, handled as flat slices.
//!
//! Selecting rows `[2, 0, 2]`: the backward scatter gives each source row the number of times it
//! was picked; `scatter_add` sums rows into segments:
//!
//! ```
//! use mmdegat::autodiff::{Indices, Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![3, 1], vec![1.0, 2.0, 3.0]).unwrap());
//! let idx: Indices = vec![2, 0, 2].into();
//! let y = t.index_select(x, &idx).unwrap();
//! assert_eq!(t.value(y).as_slice().unwrap(), &[3.0, 1.0, 3.0]);
//! let seg: Indices = vec![1, 1, 0].into();
//! let z = t.scatter_add(x, &seg, 2).unwrap(); // [x2, x0 + x1]
//! assert_eq!(t.value(z).as_slice().unwrap(), &[3.0, 3.0]);
//! let s = t.sum_all(y);
//! t.backward(s).unwrap();
//! assert_eq!(t.grad(x).unwrap().as_slice().unwrap(), &[1.0, 0.0, 2.0]);
//! ```

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Indices, Tape, Tensor, Var};

/// Checks every index is `< bound`.
pub(crate) fn check_indices(op: &'static str, index: &[usize], bound: usize) -> Result<()> {
    match index.iter().position(|&i| i >= bound) {
        Some(p) => Err(AutodiffError::Index { op, index: index[p], position: p, bound }),
        None => Ok(()),
    }
}

/// Elements per row (product of all axes after the first).
pub(crate) fn row_len(shape: &[usize]) -> usize {
    shape[1..].iter().product()
}

/// `out[idx[e]] += src[e]` over rows.
pub(crate) fn scatter_rows<T: Real>(src: &[T], index: &[usize], out: &mut [T], rl: usize) {
    for (e, &i) in index.iter().enumerate() {
        let (o, s) = (&mut out[i * rl..(i + 1) * rl], &src[e * rl..(e + 1) * rl]);
        o.iter_mut().zip(s).for_each(|(o, &s)| *o += s);
    }
}

/// `out[e] = src[idx[e]]` over rows.
pub(crate) fn gather_rows<T: Real>(src: &[T], index: &[usize], out: &mut [T], rl: usize) {
    for (e, &i) in index.iter().enumerate() {
        out[e * rl..(e + 1) * rl].copy_from_slice(&src[i * rl..(i + 1) * rl]);
    }
}

/// A recorded row gather `y[e] = x[index[e]]`.
pub(crate) struct IndexSelect {
    x: Var,
    index: Indices,
}

impl<T: Real> Backward<T> for IndexSelect {
    fn name(&self) -> &'static str {
        "index_select"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (x, index) = (self.x, &self.index[..]);
        let rl = row_len(g.shape());
        let dx = acc.slot(x).flat_mut();
        scatter_rows(g.flat(), index, dx, rl);
    }
}

/// A recorded segment sum `y[s] = sum_{e: index[e] = s} x[e]`.
pub(crate) struct ScatterAdd {
    x: Var,
    index: Indices,
}

impl<T: Real> Backward<T> for ScatterAdd {
    fn name(&self) -> &'static str {
        "scatter_add"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x]
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (x, index) = (self.x, &self.index[..]);
        let shape = acc.value(x).shape().to_vec();
        let mut dx = acc.zeros(&shape);
        gather_rows(g.flat(), index, dx.flat_mut(), row_len(&shape));
        acc.add(x, dx);
    }
}

fn rows_shape(op: &'static str, shape: &[usize]) -> Result<()> {
    if shape.is_empty() {
        return Err(AutodiffError::Invalid { op, reason: "needs a tensor of rank >= 1 (rows on axis 0)".into() });
    }
    Ok(())
}

impl<T: Real> Tape<T> {
    /// Gathers rows: `y[e] = x[index[e]]`, shape `[index.len(), x.shape[1..]]`.
    pub fn index_select(&mut self, x: Var, index: &Indices) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        rows_shape("index_select", &shape)?;
        check_indices("index_select", index, shape[0])?;
        let mut out_shape = shape.clone();
        out_shape[0] = index.len();
        let mut y = self.overwritten(&out_shape);
        let rl = row_len(&shape);
        gather_rows(self.value(x).flat(), index, y.flat_mut(), rl);
        Ok(self.push(y, &[x], IndexSelect { x, index: index.clone() }))
    }

    /// Segment sum: `y[s] = sum over e with index[e] = s of x[e]`, shape `[num, x.shape[1..]]`.
    /// `index.len()` must equal `x.shape[0]`; empty segments give zero rows.
    pub fn scatter_add(&mut self, x: Var, index: &Indices, num: usize) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        rows_shape("scatter_add", &shape)?;
        if index.len() != shape[0] {
            return Err(AutodiffError::Shape {
                op: "scatter_add",
                lhs: shape,
                rhs: vec![index.len()],
                reason: "the index must have one entry per row".into(),
            });
        }
        check_indices("scatter_add", index, num)?;
        let mut out_shape = shape.clone();
        out_shape[0] = num;
        let mut y = self.zeros(&out_shape);
        let rl = row_len(&shape);
        scatter_rows(self.value(x).flat(), index, y.flat_mut(), rl);
        Ok(self.push(y, &[x], ScatterAdd { x, index: index.clone() }))
    }
}
