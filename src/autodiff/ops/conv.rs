//! 2-D convolution (cross-correlation, as in PyTorch) by im2col + GEMM.
//!
//! For each image `b` of the batch, im2col unrolls every `C x KH x KW` input patch into a column
//! of `cols_b` (`[C KH KW, OH OW]`, zeros where the patch hangs over the padding). The
//! convolution is then one matrix product with the weight viewed as `[O, C KH KW]`:
//!
//! ```text
//! y_b = W cols_b + bias            [O, OH OW]   (the row kernel, `rowgemm`)
//! dW += g_b cols_b^T               (as dW^T += cols_b g_b^T on the row kernel, summed over the
//!                                   batch in index order)
//! dbias += sum_{pixels} g_b
//! dcols_b = W^T g_b (row kernel, with W^T formed once), then col2im scatters dcols_b back
//!                                   onto dx_b (the adjoint of im2col)
//! ```
//!
//! Shapes: `x [B, C, H, W]`, `w [O, C, KH, KW]`, `bias [O]`, `y [B, O, OH, OW]` with
//! `OH = (H + 2 pad - KH) / stride + 1` (floor), likewise `OW`. No im2col matrix outlives its
//! image's product: backward forms each again from the input for the weight gradient. The op
//! checks shapes and hands flat slices to the fast path
//! below it, [`crate::autodiff::kernels::conv`], which does the im2col, the products and the split
//! of the batch across rayon threads (`dW` summed over fixed-size groups of images in index order,
//! so the result has the same bits for any thread count).
//!
//! The same convolution written as its definition, one loop nest per quantity and no im2col, is
//! [`conv2d_reference`] (forward) and [`conv2d_backward_reference`] (`dx`, `dW`, `dbias`): read
//! those first, then the fast path as the same sums regrouped into matrix products (tests check
//! that they agree).
//!
//! A 2 x 2 kernel of ones over a 3 x 3 image sums each window; in backward, each pixel's gradient
//! is the number of windows that cover it, and the bias's the number of output pixels:
//!
//! ```
//! use mmdegat::autodiff::{Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let x = t.param(Tensor::from_shape_vec(vec![1, 1, 3, 3], (1..=9).map(f64::from).collect()).unwrap());
//! let w = t.param(Tensor::from_shape_vec(vec![1, 1, 2, 2], vec![1.0; 4]).unwrap());
//! let bias = t.param(Tensor::from_shape_vec(vec![1], vec![0.5]).unwrap());
//! let y = t.conv2d(x, w, Some(bias), 1, 0).unwrap(); // stride 1, no padding
//! assert_eq!(t.shape(y), &[1, 1, 2, 2]);
//! assert_eq!(t.value(y).as_slice().unwrap(), &[12.5, 16.5, 24.5, 28.5]);
//! let s = t.sum_all(y);
//! t.backward(s).unwrap();
//! assert_eq!(t.grad(x).unwrap().as_slice().unwrap(), &[1.0, 2.0, 1.0, 2.0, 4.0, 2.0, 1.0, 2.0, 1.0]);
//! assert_eq!(t.grad(bias).unwrap().as_slice().unwrap(), &[4.0]);
//! ```

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::kernels::conv as conv_kernels;
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Tape, Tensor, Var};

/// The geometry of one convolution call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    /// Batch size.
    pub batch: usize,
    /// Input channels.
    pub c_in: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding (both axes, both sides).
    pub pad: usize,
    /// Output height.
    pub oh: usize,
    /// Output width.
    pub ow: usize,
}

impl ConvGeom {
    /// Validates the shapes and computes the output size.
    pub fn new(x: &[usize], w: &[usize], stride: usize, pad: usize) -> Result<ConvGeom> {
        let bad = |reason: String| AutodiffError::Shape { op: "conv2d", lhs: x.to_vec(), rhs: w.to_vec(), reason };
        if x.len() != 4 || w.len() != 4 {
            return Err(bad("expected x [B, C, H, W] and w [O, C, KH, KW]".into()));
        }
        if x[1..].contains(&0) || w.contains(&0) {
            return Err(bad("channels, spatial sizes and kernel sizes must be non-zero".into()));
        }
        if x[1] != w[1] {
            return Err(bad(format!("input has {} channels, weight expects {}", x[1], w[1])));
        }
        if stride == 0 {
            return Err(AutodiffError::Invalid { op: "conv2d", reason: "stride must be >= 1".into() });
        }
        if x[2] + 2 * pad < w[2] || x[3] + 2 * pad < w[3] {
            return Err(bad(format!("kernel {}x{} does not fit the padded input", w[2], w[3])));
        }
        Ok(ConvGeom {
            batch: x[0],
            c_in: x[1],
            h: x[2],
            w: x[3],
            c_out: w[0],
            kh: w[2],
            kw: w[3],
            stride,
            pad,
            oh: (x[2] + 2 * pad - w[2]) / stride + 1,
            ow: (x[3] + 2 * pad - w[3]) / stride + 1,
        })
    }

    /// Rows of an im2col matrix: `C KH KW`.
    pub fn patch(&self) -> usize {
        self.c_in * self.kh * self.kw
    }

    /// Output pixels per image: `OH OW`.
    pub fn pixels(&self) -> usize {
        self.oh * self.ow
    }
}

/// A recorded convolution: backward reads the input's value and forms each image's im2col
/// matrix again (see [`crate::autodiff::kernels::conv::weight_grad`]).
pub(crate) struct Conv2d {
    x: Var,
    w: Var,
    b: Option<Var>,
    geom: ConvGeom,
}

impl<T: Real> Backward<T> for Conv2d {
    fn name(&self) -> &'static str {
        "conv2d"
    }

    fn inputs(&self) -> Vec<Var> {
        [Some(self.x), Some(self.w), self.b].into_iter().flatten().collect()
    }

    fn backward(&self, acc: &mut GradSlots<'_, T>, _y: &Tensor<T>, g: &Tensor<T>) {
        let (x, w, b, geom) = (self.x, self.w, self.b, &self.geom);
        let (o, gs) = (geom.c_out, g.flat());
        if let Some(b) = b.filter(|&b| acc.wants(b)) {
            // dbias = sum over images and pixels of g.
            let mut db = acc.zeros(&[o]);
            conv_kernels::bias_grad(geom, gs, db.flat_mut());
            acc.add(b, db);
        }
        if acc.wants(w) {
            // dW = sum over images of g_b cols_b^T.
            let wshape = acc.value(w).shape().to_vec();
            let mut dw = acc.overwritten(&wshape);
            conv_kernels::weight_grad(geom, acc.value(x).flat(), gs, dw.flat_mut());
            acc.add(w, dw);
        }
        if acc.wants(x) {
            // dx_b += col2im(W^T g_b).
            let (wval, dx) = acc.value_and_slot(w, x);
            conv_kernels::input_grad(geom, wval.flat(), gs, dx.flat_mut());
        }
    }
}

impl<T: Real> Tape<T> {
    /// 2-D convolution of `x [B, C, H, W]` with `w [O, C, KH, KW]` and optional `bias [O]`.
    pub fn conv2d(&mut self, x: Var, w: Var, bias: Option<Var>, stride: usize, pad: usize) -> Result<Var> {
        let geom = ConvGeom::new(self.shape(x), self.shape(w), stride, pad)?;
        if let Some(b) = bias {
            if self.shape(b) != [geom.c_out] {
                return Err(AutodiffError::Shape {
                    op: "conv2d",
                    lhs: self.shape(w).to_vec(),
                    rhs: self.shape(b).to_vec(),
                    reason: format!("bias must have shape [{}]", geom.c_out),
                });
            }
        }
        let inputs: Vec<Var> = [Some(x), Some(w), bias].into_iter().flatten().collect();
        let mut y = self.overwritten(&[geom.batch, geom.c_out, geom.oh, geom.ow]);
        {
            let bv = bias.map(|b| self.value(b).flat());
            conv_kernels::forward(&geom, self.value(x).flat(), self.value(w).flat(), bv, y.flat_mut());
        }
        Ok(self.push(y, &inputs, Conv2d { x, w, b: bias, geom }))
    }
}

/// The input pixel `(row, column)` that kernel tap `(ki, kj)` of output pixel `(i, j)` reads,
/// or `None` where the window hangs over the zero padding.
fn tap(g: &ConvGeom, i: usize, j: usize, ki: usize, kj: usize) -> Option<(usize, usize)> {
    let ih = (i * g.stride + ki).checked_sub(g.pad)?;
    let iw = (j * g.stride + kj).checked_sub(g.pad)?;
    (ih < g.h && iw < g.w).then_some((ih, iw))
}

/// The convolution as its definition: `y[n, o, i, j] = bias[o] + sum_{c, ki, kj}
/// w[o, c, ki, kj] x[n, c, i s + ki - p, j s + kj - p]`, with `x` zero outside the image. No
/// im2col, no GEMM; the recorded op is tested against it.
///
/// ```
/// use mmdegat::autodiff::ops::conv::conv2d_reference;
/// use mmdegat::autodiff::Tensor;
/// let x = Tensor::from_shape_vec(vec![1, 1, 2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
/// let w = Tensor::from_shape_vec(vec![1, 1, 1, 1], vec![10.0]).unwrap();
/// let y = conv2d_reference(&x, &w, &Tensor::from_elem(vec![1], 0.5), 1, 0).unwrap();
/// assert_eq!(y.as_slice().unwrap(), &[10.5, 20.5, 30.5, 40.5]);
/// ```
pub fn conv2d_reference<T: Real>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    bias: &Tensor<T>,
    stride: usize,
    pad: usize,
) -> Result<Tensor<T>> {
    let g = ConvGeom::new(x.shape(), w.shape(), stride, pad)?;
    super::check_output_grad("conv2d_reference (bias)", &[g.c_out], bias.shape())?;
    Ok(Tensor::from_shape_fn(vec![g.batch, g.c_out, g.oh, g.ow], |d| {
        let (n, o, i, j) = (d[0], d[1], d[2], d[3]);
        let mut acc = bias[[o]];
        for c in 0..g.c_in {
            for ki in 0..g.kh {
                for kj in 0..g.kw {
                    if let Some((ih, iw)) = tap(&g, i, j, ki, kj) {
                        acc += w[[o, c, ki, kj]] * x[[n, c, ih, iw]];
                    }
                }
            }
        }
        acc
    }))
}

/// The convolution's backward as its definition, from the output gradient `gy`: every term
/// `w[o, c, ki, kj] x[n, c, ih, iw]` of an output pixel sends `gy` times the other factor to each
/// factor's gradient, and the bias collects `gy` over every pixel it was added to. Returns
/// `(dx, dW, dbias)`. The recorded op computes the same sums as `g_b cols_b^T` and
/// `col2im(W^T g_b)`; a test checks that they agree.
///
/// ```
/// use mmdegat::autodiff::ops::conv::conv2d_backward_reference;
/// use mmdegat::autodiff::Tensor;
/// // A 2 x 2 kernel over a 3 x 3 image: with gy all ones, each pixel's gradient counts the windows
/// // covering it, times the tap that covers it (here every tap is 1).
/// let x = Tensor::from_shape_vec(vec![1, 1, 3, 3], (1..=9).map(f64::from).collect()).unwrap();
/// let w = Tensor::from_elem(vec![1, 1, 2, 2], 1.0);
/// let (dx, dw, db) = conv2d_backward_reference(&x, &w, &Tensor::ones(vec![1, 1, 2, 2]), 1, 0).unwrap();
/// assert_eq!(dx.as_slice().unwrap(), &[1.0, 2.0, 1.0, 2.0, 4.0, 2.0, 1.0, 2.0, 1.0]);
/// assert_eq!(dw.as_slice().unwrap(), &[12.0, 16.0, 24.0, 28.0]); // each tap's window sum
/// assert_eq!(db.as_slice().unwrap(), &[4.0]); // four output pixels
/// ```
pub fn conv2d_backward_reference<T: Real>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    gy: &Tensor<T>,
    stride: usize,
    pad: usize,
) -> Result<(Tensor<T>, Tensor<T>, Tensor<T>)> {
    let g = ConvGeom::new(x.shape(), w.shape(), stride, pad)?;
    let out = [g.batch, g.c_out, g.oh, g.ow];
    super::check_output_grad("conv2d_backward_reference", &out, gy.shape())?;
    let (mut dx, mut dw, mut db) =
        (Tensor::zeros(x.raw_dim()), Tensor::zeros(w.raw_dim()), Tensor::zeros(vec![g.c_out]));
    for n in 0..g.batch {
        for o in 0..g.c_out {
            for i in 0..g.oh {
                for j in 0..g.ow {
                    let gv = gy[[n, o, i, j]];
                    db[[o]] += gv;
                    for c in 0..g.c_in {
                        for ki in 0..g.kh {
                            for kj in 0..g.kw {
                                if let Some((ih, iw)) = tap(&g, i, j, ki, kj) {
                                    dx[[n, c, ih, iw]] += gv * w[[o, c, ki, kj]];
                                    dw[[o, c, ki, kj]] += gv * x[[n, c, ih, iw]];
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    Ok((dx, dw, db))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    /// Forward and backward of the recorded op against the loop-nest definitions.
    #[test]
    fn forward_and_backward_match_the_definition() {
        let mut gen = Gen::new(7);
        // the last: an input narrower than the stride
        let geometries =
            [(2, 2, 7, 6, 3, 3, 1, 1), (1, 3, 9, 9, 2, 5, 2, 2), (3, 1, 5, 5, 2, 2, 3, 0), (1, 2, 4, 1, 2, 3, 3, 1)];
        for (b, c, h, w, o, k, s, p) in geometries {
            let geometry = (b, c, h, w, o, k, s, p);
            let (xv, wv, bv) = (
                gen.uniform(&[b, c, h, w], -1.0, 1.0),
                gen.uniform(&[o, c, k, k], -1.0, 1.0),
                gen.uniform(&[o], -1.0, 1.0),
            );
            let mut tape = Tape::new();
            let (xi, wi, bi) = (tape.param(xv.clone()), tape.param(wv.clone()), tape.param(bv.clone()));
            let y = tape.conv2d(xi, wi, Some(bi), s, p).unwrap();
            let max_err = |a: &Tensor<f64>, b: &Tensor<f64>| {
                assert_eq!(a.shape(), b.shape(), "geometry {geometry:?}");
                (a - b).mapv(f64::abs).fold(0.0, |m: f64, &v| m.max(v))
            };
            let err = max_err(tape.value(y), &conv2d_reference(&xv, &wv, &bv, s, p).unwrap());
            assert!(err < 1e-12, "geometry {geometry:?}: forward max error {err}");
            let gy = gen.uniform(tape.shape(y), -1.0, 1.0);
            tape.backward_with(y, gy.clone()).unwrap();
            let (rx, rw, rb) = conv2d_backward_reference(&xv, &wv, &gy, s, p).unwrap();
            for (v, reference, name) in [(xi, rx, "dx"), (wi, rw, "dW"), (bi, rb, "dbias")] {
                let err = max_err(tape.grad(v).unwrap(), &reference);
                assert!(err < 1e-12, "geometry {geometry:?}: {name} max error {err}");
            }
        }
        let (x, w) = (Tensor::<f64>::zeros(vec![1, 1, 3, 3]), Tensor::zeros(vec![1, 1, 2, 2]));
        assert!(
            conv2d_backward_reference(&x, &w, &Tensor::zeros(vec![1, 1, 3, 3]), 1, 0).is_err(),
            "gy of the wrong shape"
        );
        let bias = Tensor::zeros(vec![2]);
        assert!(conv2d_reference(&x, &w, &bias, 1, 0).is_err(), "a bias of the wrong length");
    }

    #[test]
    fn the_spec_first_layer_has_the_spec_shape() {
        let g = ConvGeom::new(&[64, 2, 64, 64], &[16, 2, 5, 5], 2, 2).unwrap();
        assert_eq!((g.oh, g.ow, g.c_out), (32, 32, 16));
    }

    #[test]
    fn bad_geometry_is_a_typed_error_naming_both_shapes() {
        let mut tape = Tape::<f64>::new();
        let x = tape.constant(Tensor::zeros(vec![1, 3, 8, 8]));
        let w = tape.constant(Tensor::zeros(vec![4, 2, 3, 3]));
        let msg = tape.conv2d(x, w, None, 1, 0).unwrap_err().to_string();
        assert!(msg.contains("[1, 3, 8, 8]") && msg.contains("[4, 2, 3, 3]"), "{msg}");
        let w = tape.constant(Tensor::zeros(vec![4, 3, 3, 3]));
        assert!(tape.conv2d(x, w, None, 0, 0).is_err(), "stride 0");
        let big = tape.constant(Tensor::zeros(vec![4, 3, 11, 11]));
        assert!(tape.conv2d(x, big, None, 1, 1).is_err(), "kernel larger than the padded input");
    }

    /// Same bits for 1 and 2 threads: the batch split must not change any sum's order.
    #[test]
    fn gradients_are_bit_identical_across_thread_counts() {
        let mut gen = Gen::new(3);
        let x = gen.uniform(&[19, 2, 12, 12], -1.0, 1.0).mapv(|v| v as f32);
        let w = gen.uniform(&[4, 2, 5, 5], -1.0, 1.0).mapv(|v| v as f32);
        let b = gen.uniform(&[4], -1.0, 1.0).mapv(|v| v as f32);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut tape = Tape::<f32>::new();
                let (xi, wi, bi) = (tape.param(x.clone()), tape.param(w.clone()), tape.param(b.clone()));
                let y = tape.conv2d(xi, wi, Some(bi), 2, 2).unwrap();
                let y = tape.square(y);
                let s = tape.sum_all(y);
                tape.backward(s).unwrap();
                [xi, wi, bi].map(|v| tape.grad(v).unwrap().clone())
            })
        };
        assert_eq!(run(1), run(2));
    }
}
