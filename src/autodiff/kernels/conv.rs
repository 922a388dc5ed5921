//! The convolution's fast path, below the op ([`crate::autodiff::ops::conv`], whose docs give
//! the formulas and whose `conv2d_reference` is the definition): im2col + the row kernel, the
//! batch split across rayon threads image by image, and the patch matrices in whatever buffer the
//! op hands in. The op calls the four functions below and knows nothing of threads or layouts.
//!
//! ```text
//! forward      per image, in parallel: cols_b = im2col(x_b); y_b = W cols_b (+ bias)
//! weight_grad  per group of DW_GROUP images, in parallel: sum cols_b g_b^T; groups summed in order
//! input_grad   per image, in parallel: dx_b += col2im(W^T g_b), W^T formed once
//! bias_grad    per image and channel, in order: sum of g over the pixels
//! ```
//!
//! Every split is by image or by a fixed group of images, never by thread count, and partial
//! sums are combined in index order, so the results have the same bits on any number of threads.

use rayon::prelude::*;

use crate::autodiff::ops::conv::ConvGeom;
use crate::autodiff::rowgemm::{gemm_rows, gemm_rows_acc, transpose};
use crate::autodiff::scalar::Real;

/// Images per group for the batch-parallel weight gradient. Fixed (not derived from the thread
/// count) so the summation order, and therefore every bit of `dW`, never depends on threads.
const DW_GROUP: usize = 8;

impl ConvGeom {
    /// For kernel offset `k` along an axis, the output positions `o` whose input coordinate
    /// `o stride + k - pad` lies inside `0..len`, as a half-open range.
    fn valid(&self, k: usize, len: usize, out: usize) -> (usize, usize) {
        let (s, p) = (self.stride, self.pad);
        // o s + k >= p  <=>  o >= ceil((p - k) / s)
        let lo = if k >= p { 0 } else { (p - k).div_ceil(s) };
        // o s + k - p <= len - 1  <=>  o <= (len - 1 + p - k) / s
        let hi = if len + p > k { ((len - 1 + p - k) / s + 1).min(out) } else { 0 };
        (lo.min(hi), hi)
    }

    /// Unrolls one image `x_b` (`[C, H, W]`) into `cols` (`[C KH KW, OH OW]`), writing every
    /// element (zeros where a patch hangs over the padding), so `cols` may hold anything before.
    fn im2col<T: Real>(&self, x: &[T], cols: &mut [T]) {
        let (np, s) = (self.pixels(), self.stride);
        for c in 0..self.c_in {
            for ki in 0..self.kh {
                let (oh0, oh1) = self.valid(ki, self.h, self.oh);
                for kj in 0..self.kw {
                    let (ow0, ow1) = self.valid(kj, self.w, self.ow);
                    let row = &mut cols[((c * self.kh + ki) * self.kw + kj) * np..][..np];
                    for (oh, dst) in row.chunks_exact_mut(self.ow).enumerate() {
                        if !(oh0..oh1).contains(&oh) {
                            dst.fill(T::zero());
                            continue;
                        }
                        let ih = oh * s + ki - self.pad;
                        let src = &x[(c * self.h + ih) * self.w..][..self.w];
                        dst[..ow0].fill(T::zero());
                        for ow in ow0..ow1 {
                            dst[ow] = src[ow * s + kj - self.pad];
                        }
                        dst[ow1..].fill(T::zero());
                    }
                }
            }
        }
    }

    /// The adjoint of [`ConvGeom::im2col`]: accumulates `cols` back onto one image's gradient.
    fn col2im<T: Real>(&self, cols: &[T], dx: &mut [T]) {
        let (np, s) = (self.pixels(), self.stride);
        for c in 0..self.c_in {
            for ki in 0..self.kh {
                let (oh0, oh1) = self.valid(ki, self.h, self.oh);
                for kj in 0..self.kw {
                    let (ow0, ow1) = self.valid(kj, self.w, self.ow);
                    let row = &cols[((c * self.kh + ki) * self.kw + kj) * np..][..np];
                    for oh in oh0..oh1 {
                        let ih = oh * s + ki - self.pad;
                        let dst = &mut dx[(c * self.h + ih) * self.w..][..self.w];
                        let src = &row[oh * self.ow..][..self.ow];
                        for ow in ow0..ow1 {
                            dst[ow * s + kj - self.pad] += src[ow];
                        }
                    }
                }
            }
        }
    }
}

/// `y = conv(x, W) + bias` for the whole batch: `xs [B, C, H, W]`, `ws [O, C KH KW]`,
/// `bias [O]`, `ys [B, O, OH OW]` (overwritten); `cols [B, C KH KW, OH OW]` receives every image's
/// patch matrix (overwritten), which backward reads.
pub(crate) fn forward<T: Real>(g: &ConvGeom, xs: &[T], ws: &[T], bias: Option<&[T]>, ys: &mut [T], cols: &mut [T]) {
    let (np, kk, o) = (g.pixels(), g.patch(), g.c_out);
    let img = g.c_in * g.h * g.w;
    let one_image = |xb: &[T], yb: &mut [T], cb: &mut [T]| {
        g.im2col(xb, cb);
        gemm_rows(ws, cb, yb, o, kk, np);
        if let Some(bv) = bias {
            for (row, &bo) in yb.chunks_exact_mut(np).zip(bv) {
                row.iter_mut().for_each(|v| *v += bo);
            }
        }
    };
    xs.par_chunks(img)
        .zip(ys.par_chunks_mut(o * np))
        .zip(cols.par_chunks_mut(kk * np))
        .for_each(|((xb, yb), cb)| one_image(xb, yb, cb));
}

/// `dbias[o] = sum over images and pixels of g` (overwrites `db [O]`'s zeros by accumulating).
pub(crate) fn bias_grad<T: Real>(g: &ConvGeom, gs: &[T], db: &mut [T]) {
    let np = g.pixels();
    for gb in gs.chunks_exact(g.c_out * np) {
        for (oc, px) in gb.chunks_exact(np).enumerate() {
            db[oc] += px.iter().copied().sum::<T>();
        }
    }
}

/// `dW [O, C KH KW] = sum_b g_b cols_b^T` (overwritten), computed as `dW^T += cols_b g_b^T` on the
/// row kernel (`g_b^T` is the small transpose, `O x OH OW` against `cols_b`'s `C KH KW x OH OW`),
/// in groups of [`DW_GROUP`] images in parallel, the groups' partial sums added in group order.
pub(crate) fn weight_grad<T: Real>(g: &ConvGeom, gs: &[T], cols: &[T], dw: &mut [T]) {
    let (np, kk, o) = (g.pixels(), g.patch(), g.c_out);
    let partials: Vec<Vec<T>> = gs
        .par_chunks(DW_GROUP * o * np)
        .zip(cols.par_chunks(DW_GROUP * kk * np))
        .map(|(gg, cg)| {
            let mut part = vec![T::zero(); kk * o];
            let mut gt = vec![T::zero(); np * o];
            for (gb, cb) in gg.chunks_exact(o * np).zip(cg.chunks_exact(kk * np)) {
                transpose(gb, o, np, &mut gt);
                gemm_rows_acc(cb, &gt, &mut part, kk, np, o);
            }
            part
        })
        .collect();
    let mut dwt = vec![T::zero(); kk * o];
    for part in partials {
        dwt.iter_mut().zip(part).for_each(|(d, p)| *d += p);
    }
    transpose(&dwt, kk, o, dw);
}

/// `dx_b += col2im(W^T g_b)` for every image, in parallel: `ws [O, C KH KW]`, `gs [B, O, OH OW]`,
/// `dx [B, C, H, W]` (accumulated into). `W^T` is formed once, so each image's product runs on
/// the row kernel.
pub(crate) fn input_grad<T: Real>(g: &ConvGeom, ws: &[T], gs: &[T], dx: &mut [T]) {
    let (np, kk, o) = (g.pixels(), g.patch(), g.c_out);
    let img = g.c_in * g.h * g.w;
    let mut wt = vec![T::zero(); kk * o];
    transpose(ws, o, kk, &mut wt);
    dx.par_chunks_mut(img).zip(gs.par_chunks(o * np)).for_each_init(
        || vec![T::zero(); kk * np],
        |dcols, (dxb, gb)| {
            gemm_rows(&wt, gb, dcols, kk, o, np);
            g.col2im(dcols, dxb);
        },
    );
}
