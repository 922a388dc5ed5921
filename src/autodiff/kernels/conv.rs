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
//!
//! With a stride above 1, a patch row reads every `stride`-th input column, which element by
//! element was a quarter of CNN-PPO's train step. So im2col first rewrites the image's rows in
//! their stride phases (columns `0, s, 2s, ..`, then `1, 1 + s, ..`) and copies contiguous runs;
//! col2im accumulates onto the gradient in the same layout and writes it back. Both only move
//! numbers (col2im adds the same terms in the same order), so no bit changes.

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

    /// Where input column `i` of a row lands in its phase layout ([`to_phases`]): phase
    /// `i mod stride`, which starts after the shorter-indexed phases, position `i / stride` in it.
    fn phase_index(&self, i: usize) -> usize {
        let (s, p) = (self.stride, i % self.stride);
        (0..p).map(|q| self.w.saturating_sub(q).div_ceil(s)).sum::<usize>() + i / s
    }
}

/// Rewrites every row of one image (`[C, H, W]`) in its stride phases: columns `0, s, 2s, ..`,
/// then `1, 1 + s, ..`, and so on. A patch row reads every `s`-th column from some offset, which
/// is one contiguous run of one phase, so im2col copies runs instead of gathering element by
/// element. For stride 1 the layout is the image itself and nothing calls this.
#[inline(always)]
fn to_phases<T: Copy>(g: &ConvGeom, x: &[T], ph: &mut [T]) {
    for (row, out) in x.chunks_exact(g.w).zip(ph.chunks_exact_mut(g.w)) {
        if g.stride == 2 {
            // the common case, as pairs (which the compiler can vectorise)
            let (even, odd) = out.split_at_mut(g.w.div_ceil(2));
            for ((e, o), pair) in even.iter_mut().zip(odd.iter_mut()).zip(row.chunks_exact(2)) {
                (*e, *o) = (pair[0], pair[1]);
            }
            if g.w % 2 == 1 {
                even[g.w / 2] = row[g.w - 1];
            }
            continue;
        }
        let mut k = 0;
        for p in 0..g.stride {
            for &v in row.iter().skip(p).step_by(g.stride) {
                out[k] = v;
                k += 1;
            }
        }
    }
}

/// The inverse of [`to_phases`].
#[inline(always)]
fn from_phases<T: Copy>(g: &ConvGeom, ph: &[T], x: &mut [T]) {
    for (row, src) in x.chunks_exact_mut(g.w).zip(ph.chunks_exact(g.w)) {
        if g.stride == 2 {
            let (even, odd) = src.split_at(g.w.div_ceil(2));
            for ((&e, &o), pair) in even.iter().zip(odd).zip(row.chunks_exact_mut(2)) {
                (pair[0], pair[1]) = (e, o);
            }
            if g.w % 2 == 1 {
                row[g.w - 1] = even[g.w / 2];
            }
            continue;
        }
        let mut k = 0;
        for p in 0..g.stride {
            for v in row.iter_mut().skip(p).step_by(g.stride) {
                *v = src[k];
                k += 1;
            }
        }
    }
}

wide_fn! {
    /// Unrolls one image `x_b` (`[C, H, W]`) into `cols` (`[C KH KW, OH OW]`), writing every
    /// element (zeros where a patch hangs over the padding), so `cols` may hold anything before.
    /// `ph` (`C H W`) is scratch for the stride phases when the stride is above 1.
    fn im2col<T: Real>(g: &ConvGeom, x: &[T], ph: &mut [T], cols: &mut [T]) {
        let np = g.pixels();
        let x = if g.stride > 1 {
            to_phases(g, x, ph);
            &*ph
        } else {
            x
        };
        for c in 0..g.c_in {
            for ki in 0..g.kh {
                let (oh0, oh1) = g.valid(ki, g.h, g.oh);
                for kj in 0..g.kw {
                    let (ow0, ow1) = g.valid(kj, g.w, g.ow);
                    let row = &mut cols[((c * g.kh + ki) * g.kw + kj) * np..][..np];
                    for (oh, dst) in row.chunks_exact_mut(g.ow).enumerate() {
                        if !(oh0..oh1).contains(&oh) || ow0 == ow1 {
                            dst.fill(T::zero());
                            continue;
                        }
                        let ih = oh * g.stride + ki - g.pad;
                        // dst[ow] = x[c, ih, ow stride + kj - pad] for ow in ow0..ow1: one run
                        let start = g.phase_index(ow0 * g.stride + kj - g.pad);
                        let src = &x[(c * g.h + ih) * g.w + start..][..ow1 - ow0];
                        dst[..ow0].fill(T::zero());
                        dst[ow0..ow1].copy_from_slice(src);
                        dst[ow1..].fill(T::zero());
                    }
                }
            }
        }
    }
}

wide_fn! {
    /// The adjoint of [`im2col`]: accumulates `cols` back onto one image's gradient `dx`. With
    /// a stride above 1 it accumulates onto `dx` rewritten in its phases (`ph`, scratch of `C H
    /// W`) and writes the result back, so every element still sums its terms onto its old value
    /// in the same order.
    fn col2im<T: Real>(g: &ConvGeom, cols: &[T], ph: &mut [T], dx: &mut [T]) {
        let np = g.pixels();
        let strided = g.stride > 1;
        if strided {
            to_phases(g, dx, ph);
        }
        let acc: &mut [T] = if strided { ph } else { dx };
        for c in 0..g.c_in {
            for ki in 0..g.kh {
                let (oh0, oh1) = g.valid(ki, g.h, g.oh);
                for kj in 0..g.kw {
                    let (ow0, ow1) = g.valid(kj, g.w, g.ow);
                    if ow0 == ow1 {
                        continue;
                    }
                    let start = g.phase_index(ow0 * g.stride + kj - g.pad);
                    let row = &cols[((c * g.kh + ki) * g.kw + kj) * np..][..np];
                    for oh in oh0..oh1 {
                        let ih = oh * g.stride + ki - g.pad;
                        let dst = &mut acc[(c * g.h + ih) * g.w + start..][..ow1 - ow0];
                        let src = &row[oh * g.ow..][ow0..ow1];
                        dst.iter_mut().zip(src).for_each(|(d, &v)| *d += v);
                    }
                }
            }
        }
        if strided {
            from_phases(g, ph, dx);
        }
    }
}

/// Scratch for one image's stride phases (empty at stride 1, which needs none).
fn phase_scratch<T: Real>(g: &ConvGeom) -> Vec<T> {
    vec![T::zero(); if g.stride > 1 { g.c_in * g.h * g.w } else { 0 }]
}

/// `y = conv(x, W) + bias` for the whole batch: `xs [B, C, H, W]`, `ws [O, C KH KW]`,
/// `bias [O]`, `ys [B, O, OH OW]` (overwritten); `cols [B, C KH KW, OH OW]` receives every image's
/// patch matrix (overwritten), which backward reads.
pub(crate) fn forward<T: Real>(g: &ConvGeom, xs: &[T], ws: &[T], bias: Option<&[T]>, ys: &mut [T], cols: &mut [T]) {
    let (np, kk, o) = (g.pixels(), g.patch(), g.c_out);
    let img = g.c_in * g.h * g.w;
    let one_image = |ph: &mut Vec<T>, xb: &[T], yb: &mut [T], cb: &mut [T]| {
        im2col(g, xb, ph, cb);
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
        .for_each_init(|| phase_scratch(g), |ph, ((xb, yb), cb)| one_image(ph, xb, yb, cb));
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
        || (vec![T::zero(); kk * np], phase_scratch(g)),
        |(dcols, ph), (dxb, gb)| {
            gemm_rows(&wt, gb, dcols, kk, o, np);
            col2im(g, dcols, ph, dxb);
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// For every stride and width (odd widths give phases of unequal length, widths below the
    /// stride empty ones), `phase_index(i)` finds column `i` in the phase layout, and
    /// `from_phases` undoes `to_phases`.
    #[test]
    fn the_phase_layout_finds_every_column_and_inverts() {
        for stride in 2..=4 {
            for w in 1..=11 {
                let g = ConvGeom::new(&[1, 2, 3, w], &[1, 2, 1, 1], stride, 0).unwrap();
                let x: Vec<f64> = (0..2 * 3 * w).map(|i| i as f64).collect();
                let mut ph = vec![f64::NAN; x.len()];
                to_phases(&g, &x, &mut ph);
                for (row, prow) in x.chunks_exact(w).zip(ph.chunks_exact(w)) {
                    for (i, &v) in row.iter().enumerate() {
                        assert_eq!(prow[g.phase_index(i)], v, "stride {stride}, width {w}, column {i}");
                    }
                }
                let mut back = vec![f64::NAN; x.len()];
                from_phases(&g, &ph, &mut back);
                assert_eq!(back, x, "stride {stride}, width {w}");
            }
        }
    }
}
