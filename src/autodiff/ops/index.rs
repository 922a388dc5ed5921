//! Row gathers and scatters by an index vector: the message-passing primitives of graph layers.
//!
//! - `index_select(x, idx)`: `y[e] = x[idx[e]]` (rows). Backward scatters: `dx[idx[e]] += g[e]`.
//! - `scatter_add(x, idx, num)`: `y[s] = sum_{e: idx[e] = s} x[e]`, a *segment sum* into `num`
//!   rows (rows nobody points to stay zero). Backward gathers: `dx[e] = g[idx[e]]`.
//!
//! - `spmm(x, w, src, dst, num)`: `y[i] = sum_{e: dst[e] = i} w[e] x[src[e]]`, the product of the
//!   sparse matrix `A[dst_e, src_e] = w_e` with `x` (a GCN layer's normalised message passing).
//!   Backward: `dx[src[e]] += w[e] g[dst[e]]` and `dw[e] = g[dst[e]] . x[src[e]]`. It is
//!   `scatter_add(index_select(x, src) * w, dst, num)` in one pass, without the `[E, D]`
//!   messages, and adds the same products in the same edge order, so it gives those three ops'
//!   bits exactly (a test checks it).
//!
//! `index_select` and `scatter_add` are each other's adjoint. Rows are everything after axis 0,
//! handled as flat slices.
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

/// A recorded sparse-dense product `y[i] = sum_{e: dst[e] = i} w[e] x[src[e]]`.
pub(crate) struct Spmm {
    x: Var,
    w: Var,
    src: Indices,
    dst: Indices,
}

impl<T: Real> Backward<T> for Spmm {
    fn name(&self) -> &'static str {
        "spmm"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.x, self.w]
    }

    /// `dx[src[e]] += w[e] g[dst[e]]` and `dw[e] = g[dst[e]] . x[src[e]]`, edge by edge in order.
    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (x, w, src, dst) = (self.x, self.w, &self.src[..], &self.dst[..]);
        let rl = row_len(g.shape());
        let (gs, ws) = (g.flat(), acc.value(w).flat());
        if acc.wants(w) {
            let xs = acc.value(x).flat();
            let mut dw = acc.overwritten(acc.value(w).shape());
            for (dwe, (&s, &d)) in dw.flat_mut().iter_mut().zip(src.iter().zip(dst)) {
                let (gr, xr) = (&gs[d * rl..(d + 1) * rl], &xs[s * rl..(s + 1) * rl]);
                *dwe = gr.iter().zip(xr).fold(T::zero(), |a, (&g, &x)| a + g * x);
            }
            acc.add(w, dw);
        }
        if acc.wants(x) {
            let dx = acc.slot(x).flat_mut();
            for (e, (&s, &d)) in src.iter().zip(dst).enumerate() {
                let (o, gr, we) = (&mut dx[s * rl..(s + 1) * rl], &gs[d * rl..(d + 1) * rl], ws[e]);
                o.iter_mut().zip(gr).for_each(|(o, &g)| *o += g * we);
            }
        }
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

    /// Sparse-dense product: `y[i] = sum over e with dst[e] = i of w[e] x[src[e]]`, shape
    /// `[num, x.shape[1..]]` (see the module docs). `w` holds one weight per edge (`[E]` or
    /// `[E, 1]`), `src` entries are rows of `x` and `dst` entries are `< num`; rows nobody
    /// points to stay zero. Differentiable in `x` and `w`.
    ///
    /// ```
    /// use mmdegat::autodiff::{Indices, Tape, Tensor};
    /// let mut t = Tape::<f64>::new();
    /// let x = t.param(Tensor::from_shape_vec(vec![2, 1], vec![1.0, 10.0]).unwrap());
    /// let w = t.constant(Tensor::from_shape_vec(vec![3, 1], vec![0.5, 2.0, 3.0]).unwrap());
    /// let (src, dst): (Indices, Indices) = (vec![0, 1, 1].into(), vec![0, 0, 1].into());
    /// let y = t.spmm(x, w, &src, &dst, 2).unwrap();
    /// assert_eq!(t.value(y).as_slice().unwrap(), &[0.5 + 20.0, 30.0]);
    /// let s = t.sum_all(y);
    /// t.backward(s).unwrap();
    /// assert_eq!(t.grad(x).unwrap().as_slice().unwrap(), &[0.5, 5.0]); // column sums of A
    /// ```
    pub fn spmm(&mut self, x: Var, w: Var, src: &Indices, dst: &Indices, num: usize) -> Result<Var> {
        let shape = self.shape(x).to_vec();
        rows_shape("spmm", &shape)?;
        let wshape = self.shape(w).to_vec();
        let w_ok = matches!(wshape.as_slice(), [e] | [e, 1] if *e == src.len());
        if !w_ok || src.len() != dst.len() {
            return Err(AutodiffError::Shape {
                op: "spmm",
                lhs: wshape,
                rhs: vec![src.len(), dst.len()],
                reason: "src, dst and the weights must have one entry per edge (weights [E] or [E, 1])".into(),
            });
        }
        check_indices("spmm", src, shape[0])?;
        check_indices("spmm", dst, num)?;
        let mut out_shape = shape.clone();
        out_shape[0] = num;
        let mut y = self.zeros(&out_shape);
        let rl = row_len(&shape);
        {
            let (xs, ws, ys) = (self.value(x).flat(), self.value(w).flat(), y.flat_mut());
            for (e, (&s, &d)) in src.iter().zip(dst.iter()).enumerate() {
                let (o, xr, we) = (&mut ys[d * rl..(d + 1) * rl], &xs[s * rl..(s + 1) * rl], ws[e]);
                o.iter_mut().zip(xr).for_each(|(o, &x)| *o += x * we);
            }
        }
        Ok(self.push(y, &[x, w], Spmm { x, w, src: src.clone(), dst: dst.clone() }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    /// Values and both gradients of `sum(y * seed)`, with `y` from `spmm` or from the three ops
    /// it fuses.
    fn run(
        fused: bool,
        x: &Tensor<f32>,
        w: &Tensor<f32>,
        src: &Indices,
        dst: &Indices,
        num: usize,
        seed: &Tensor<f32>,
    ) -> [Tensor<f32>; 3] {
        let mut t = Tape::<f32>::new();
        let (xv, wv) = (t.param(x.clone()), t.param(w.clone()));
        let y = if fused {
            t.spmm(xv, wv, src, dst, num).unwrap()
        } else {
            let m = t.index_select(xv, src).unwrap();
            let m = t.mul(m, wv).unwrap();
            t.scatter_add(m, dst, num).unwrap()
        };
        t.backward_with(y, seed.clone()).unwrap();
        [t.value(y).clone(), t.grad(xv).unwrap().clone(), t.grad(wv).unwrap().clone()]
    }

    #[test]
    fn spmm_gives_the_bits_of_gather_scale_scatter() {
        // 300 edges over 40 nodes, the last 5 of which receive nothing; repeated edges included.
        let mut g = Gen::new(7);
        let (src, dst) = (g.indices(300, 40), g.indices(300, 35));
        let f32s = |t: Tensor<f64>| t.mapv(|v| v as f32);
        let x = f32s(g.uniform(&[40, 16], -1.0, 1.0));
        let w = f32s(g.uniform(&[300, 1], 0.1, 1.0));
        let seed = f32s(g.uniform(&[40, 16], -1.0, 1.0));
        let [fy, fx, fw] = run(true, &x, &w, &src, &dst, 40, &seed);
        let [cy, cx, _] = run(false, &x, &w, &src, &dst, 40, &seed);
        assert_eq!(fy, cy, "values");
        assert_eq!(fx, cx, "gradient of x");
        assert!(fy.slice(ndarray::s![35.., ..]).iter().all(|&v| v == 0.0), "rows nobody points to");
        // The weights' gradient against its definition in f64.
        for (e, (&s, &d)) in src.iter().zip(dst.iter()).enumerate() {
            let want: f64 = (0..16).map(|c| seed[[d, c]] as f64 * x[[s, c]] as f64).sum();
            assert!((fw[[e, 0]] as f64 - want).abs() < 1e-5, "edge {e}");
        }
    }

    #[test]
    fn spmm_rejects_mismatched_edges_and_weights() {
        let mut t = Tape::<f64>::new();
        let x = t.constant(Tensor::zeros(vec![3, 2]));
        let w = t.constant(Tensor::zeros(vec![2, 1]));
        let (src, dst): (Indices, Indices) = (vec![0, 1].into(), vec![1, 1].into());
        assert!(t.spmm(x, w, &src, &dst, 2).is_ok());
        assert!(t.spmm(x, w, &src, &vec![1].into(), 2).is_err(), "dst length");
        let w3 = t.constant(Tensor::zeros(vec![2, 2]));
        assert!(t.spmm(x, w3, &src, &dst, 2).is_err(), "weights [E, 2]");
        assert!(t.spmm(x, w, &vec![0, 3].into(), &dst, 2).is_err(), "src row 3 of 3");
        assert!(t.spmm(x, w, &src, &vec![0, 2].into(), 2).is_err(), "dst 2 of 2");
    }
}
