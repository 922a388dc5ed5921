//! The convolution's fast path, below the op ([`crate::autodiff::ops::conv`], whose docs give
//! the formulas and whose `conv2d_reference` is the definition): im2col + the row kernel, the
//! batch split across rayon threads image by image, each image's patch matrix in a per-thread
//! scratch buffer. The op calls the four functions below and knows nothing of threads or layouts.
//!
//! ```text
//! forward      per image, in parallel: cols_b = im2col(x_b); y_b = W cols_b (+ bias)
//! weight_grad  per group of DW_GROUP images, in parallel: cols_b = im2col(x_b) again, sum
//!              cols_b g_b^T; groups summed in order
//! input_grad   per image, in parallel: dx_b += col2im(W^T g_b), W^T formed once
//! bias_grad    per image, in parallel: each channel's sum of g over the pixels; images added in order
//! ```
//!
//! Every split is by image or by a fixed group of images, never by thread count, and partial
//! sums are combined in index order, so the results have the same bits on any number of threads.
//!
//! With a stride above 1, a patch row reads every `stride`-th input column, which element by
//! element was a quarter of CNN-PPO's train step; and near the border it reads padding, which
//! cut each row into a zero fill, a copy and another fill (calls to `memset` and `memcpy` of a
//! few values each, a fifth of CNN-PPO's forward). So im2col first writes the image once
//! zero-padded, each padded row in its stride phases (columns `0, s, 2s, ..`, then
//! `1, 1 + s, ..`): every row of every patch row is then one run of `OW` values, copied whole.
//! col2im accumulates onto the gradient in the same layout and copies the interior back. Both
//! only move numbers (col2im adds the same terms in the same order), so no bit changes.

use rayon::prelude::*;

use super::rowgemm::{gemm_rows, gemm_rows_acc, transpose};
use crate::autodiff::ops::conv::ConvGeom;
use crate::autodiff::scalar::Real;

/// Images per group for the batch-parallel weight gradient. Fixed (not derived from the thread
/// count) so the summation order, and therefore every bit of `dW`, never depends on threads.
const DW_GROUP: usize = 8;

impl ConvGeom {
    /// The padded image's height `H + 2 pad` and width `W + 2 pad`.
    fn padded(&self) -> (usize, usize) {
        (self.h + 2 * self.pad, self.w + 2 * self.pad)
    }

    /// Where column `q` of a padded row lies in its phase layout ([`to_padded_phases`]): phase
    /// `q mod stride`, which starts after the lower phases, at position `q / stride` in it.
    fn phase_pos(&self, q: usize) -> usize {
        let (s, wp) = (self.stride, self.w + 2 * self.pad);
        (0..q % s).map(|r| wp.saturating_sub(r).div_ceil(s)).sum::<usize>() + q / s
    }

    /// Whether im2col can read the image as it is: no padding and stride 1.
    fn reads_in_place(&self) -> bool {
        self.pad == 0 && self.stride == 1
    }
}

/// Writes one image (`[C, H, W]`) zero-padded (`[C, H + 2 pad, W + 2 pad]`) with every padded row
/// in its stride phases: columns `0, s, 2s, ..`, then `1, 1 + s, ..`, and so on. Row `oh` of a
/// patch row `(c, ki, kj)` of im2col reads padded row `oh s + ki` at columns `ow s + kj`, `ow` in
/// `0..OW`: in this layout that is one contiguous run of `OW` values, the same length for every
/// patch row, with the padding's zeros in place, so im2col is nothing but equal-length copies.
#[inline(always)]
fn to_padded_phases<T: Real>(g: &ConvGeom, x: &[T], ph: &mut [T]) {
    let (hp, wp) = g.padded();
    // The border is the zeros; the interior is overwritten below.
    ph.fill(T::zero());
    for (xc, pc) in x.chunks_exact(g.h * g.w).zip(ph.chunks_exact_mut(hp * wp)) {
        for (row, out) in xc.chunks_exact(g.w).zip(pc[g.pad * wp..].chunks_exact_mut(wp)) {
            row_to_phases(g, row, out);
        }
    }
}

/// The inverse of [`to_padded_phases`] on the interior: copies the image back out of `ph`.
#[inline(always)]
fn from_padded_phases<T: Real>(g: &ConvGeom, ph: &[T], x: &mut [T]) {
    let (hp, wp) = g.padded();
    for (xc, pc) in x.chunks_exact_mut(g.h * g.w).zip(ph.chunks_exact(hp * wp)) {
        for (row, src) in xc.chunks_exact_mut(g.w).zip(pc[g.pad * wp..].chunks_exact(wp)) {
            row_from_phases(g, src, row);
        }
    }
}

/// The disjoint runs `buf[b0..b0 + n0]` and `buf[b1..b1 + n1]`, both mutable.
fn two_runs<T>(buf: &mut [T], (b0, n0): (usize, usize), (b1, n1): (usize, usize)) -> (&mut [T], &mut [T]) {
    if b0 < b1 {
        let (lo, hi) = buf.split_at_mut(b1);
        (&mut lo[b0..b0 + n0], &mut hi[..n1])
    } else {
        let (lo, hi) = buf.split_at_mut(b0);
        (&mut hi[..n0], &mut lo[b1..b1 + n1])
    }
}

/// One image row (`W` values) into its padded row's phase layout (`out`, `W + 2 pad` values):
/// the columns `r, r + s, r + 2s, ..` of the row are consecutive in one phase, from
/// `phase_pos(r + pad)` on.
#[inline(always)]
fn row_to_phases<T: Copy>(g: &ConvGeom, row: &[T], out: &mut [T]) {
    if g.stride == 2 && g.w >= 2 {
        // The common case, as pairs (which the compiler can vectorise): even columns land in
        // one run, odd ones in the other.
        let (n0, n1) = (g.w.div_ceil(2), g.w / 2);
        let (at0, at1) = two_runs(out, (g.phase_pos(g.pad), n0), (g.phase_pos(g.pad + 1), n1));
        for ((p, q), pair) in at0.iter_mut().zip(at1.iter_mut()).zip(row.chunks_exact(2)) {
            (*p, *q) = (pair[0], pair[1]);
        }
        if g.w % 2 == 1 {
            at0[n0 - 1] = row[g.w - 1];
        }
        return;
    }
    for r in 0..g.stride.min(g.w) {
        let base = g.phase_pos(r + g.pad);
        for (o, &v) in out[base..].iter_mut().zip(row.iter().skip(r).step_by(g.stride)) {
            *o = v;
        }
    }
}

/// The inverse of [`row_to_phases`].
#[inline(always)]
fn row_from_phases<T: Copy>(g: &ConvGeom, src: &[T], row: &mut [T]) {
    if g.stride == 2 && g.w >= 2 {
        let (n0, n1) = (g.w.div_ceil(2), g.w / 2);
        let (b0, b1) = (g.phase_pos(g.pad), g.phase_pos(g.pad + 1));
        let (at0, at1) = (&src[b0..b0 + n0], &src[b1..b1 + n1]);
        for ((&p, &q), pair) in at0.iter().zip(at1).zip(row.chunks_exact_mut(2)) {
            (pair[0], pair[1]) = (p, q);
        }
        if g.w % 2 == 1 {
            row[g.w - 1] = at0[n0 - 1];
        }
        return;
    }
    for r in 0..g.stride.min(g.w) {
        let base = g.phase_pos(r + g.pad);
        for (v, &s) in row.iter_mut().skip(r).step_by(g.stride).zip(&src[base..]) {
            *v = s;
        }
    }
}

/// `dst` (whole runs of `run` values) from runs of `src` that start `step` apart. The usual
/// output widths get a copy of a length known to the compiler, which it writes as a few vector
/// moves instead of a call to `memcpy` (which for 8 to 32 values costs more than the copy).
#[inline(always)]
fn copy_runs<T: Copy>(dst: &mut [T], src: &[T], run: usize, step: usize) {
    #[inline(always)]
    fn fixed<T: Copy, const N: usize>(dst: &mut [T], src: &[T], step: usize) {
        for (r, d) in dst.chunks_exact_mut(N).enumerate() {
            let s: &[T; N] = src[r * step..][..N].try_into().expect("N values");
            let d: &mut [T; N] = d.try_into().expect("N values");
            *d = *s;
        }
    }
    match run {
        8 => fixed::<T, 8>(dst, src, step),
        16 => fixed::<T, 16>(dst, src, step),
        32 => fixed::<T, 32>(dst, src, step),
        64 => fixed::<T, 64>(dst, src, step),
        _ => {
            for (r, d) in dst.chunks_exact_mut(run).enumerate() {
                d.copy_from_slice(&src[r * step..][..run]);
            }
        }
    }
}

wide_fn! {
    /// Unrolls one image `x_b` (`[C, H, W]`) into `cols` (`[C KH KW, OH OW]`), writing every
    /// element (zeros where a patch hangs over the padding), so `cols` may hold anything before.
    /// `ph` (`C (H + 2 pad) (W + 2 pad)`) is scratch for the padded phase layout, unused when
    /// the convolution reads the image in place.
    fn im2col<T: Real>(g: &ConvGeom, x: &[T], ph: &mut [T], cols: &mut [T]) {
        let np = g.pixels();
        let (hp, wp) = g.padded();
        let x = if g.reads_in_place() {
            x
        } else {
            to_padded_phases(g, x, ph);
            &*ph
        };
        for c in 0..g.c_in {
            for ki in 0..g.kh {
                for kj in 0..g.kw {
                    let row = &mut cols[((c * g.kh + ki) * g.kw + kj) * np..][..np];
                    // output row oh reads padded row oh s + ki from the place of column kj
                    let first = (c * hp + ki) * wp + g.phase_pos(kj);
                    copy_runs(row, &x[first..], g.ow, g.stride * wp);
                }
            }
        }
    }
}

wide_fn! {
    /// The adjoint of [`im2col`]: accumulates `cols` back onto one image's gradient `dx`. Unless
    /// the convolution reads the image in place, it accumulates onto `dx` rewritten in the
    /// padded phase layout (`ph`, scratch) and copies the interior back, so every element still
    /// sums its terms onto its old value in the same order (the terms landing on the padding are
    /// dropped).
    fn col2im<T: Real>(g: &ConvGeom, cols: &[T], ph: &mut [T], dx: &mut [T]) {
        let np = g.pixels();
        let (hp, wp) = g.padded();
        let in_place = g.reads_in_place();
        if !in_place {
            to_padded_phases(g, dx, ph);
        }
        {
            let acc: &mut [T] = if in_place { dx } else { ph };
            for c in 0..g.c_in {
                for ki in 0..g.kh {
                    for kj in 0..g.kw {
                        let row = &cols[((c * g.kh + ki) * g.kw + kj) * np..][..np];
                        let first = (c * hp + ki) * wp + g.phase_pos(kj);
                        for (oh, src) in row.chunks_exact(g.ow).enumerate() {
                            let dst = &mut acc[first + oh * g.stride * wp..][..g.ow];
                            dst.iter_mut().zip(src).for_each(|(d, &v)| *d += v);
                        }
                    }
                }
            }
        }
        if !in_place {
            from_padded_phases(g, ph, dx);
        }
    }
}

/// Scratch for one image's padded phase layout (empty when the image is read in place).
fn phase_scratch<T: Real>(g: &ConvGeom) -> Vec<T> {
    let (hp, wp) = g.padded();
    vec![T::zero(); if g.reads_in_place() { 0 } else { g.c_in * hp * wp }]
}

/// `y = conv(x, W) + bias` for the whole batch: `xs [B, C, H, W]`, `ws [O, C KH KW]`,
/// `bias [O]`, `ys [B, O, OH OW]` (overwritten). Each image's patch matrix is formed in a
/// per-thread scratch buffer small enough to stay in cache, used at once and overwritten by the
/// next image's.
pub(crate) fn forward<T: Real>(g: &ConvGeom, xs: &[T], ws: &[T], bias: Option<&[T]>, ys: &mut [T]) {
    let (np, kk, o) = (g.pixels(), g.patch(), g.c_out);
    let img = g.c_in * g.h * g.w;
    let one_image = |(ph, cb): &mut (Vec<T>, Vec<T>), xb: &[T], yb: &mut [T]| {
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
        .for_each_init(|| (phase_scratch(g), vec![T::zero(); kk * np]), |s, (xb, yb)| one_image(s, xb, yb));
}

/// `dbias[o] += sum over images and pixels of g` (`db [O]`). Each image's per-channel sums are
/// formed in parallel (a channel's pixels added left to right, as `Iterator::sum` adds them)
/// and added to `db` image after image: the order one loop over the batch would use, so the
/// bits do not depend on the threads.
pub(crate) fn bias_grad<T: Real>(g: &ConvGeom, gs: &[T], db: &mut [T]) {
    let (np, o) = (g.pixels(), g.c_out);
    let sums: Vec<Vec<T>> =
        gs.par_chunks(o * np).map(|gb| gb.chunks_exact(np).map(|px| px.iter().copied().sum::<T>()).collect()).collect();
    for s in sums {
        db.iter_mut().zip(&s).for_each(|(d, &v)| *d += v);
    }
}

/// `dW [O, C KH KW] = sum_b g_b cols_b^T` (overwritten), computed as `dW^T += cols_b g_b^T` on the
/// row kernel (`g_b^T` is the small transpose, `O x OH OW` against `cols_b`'s `C KH KW x OH OW`),
/// in groups of [`DW_GROUP`] images in parallel, the groups' partial sums added in group order.
/// Each image's patch matrix is formed again from `xs` in a scratch buffer that stays in cache:
/// cheaper than keeping the whole batch's from the forward pass (tens of MiB, written to memory
/// and read back).
pub(crate) fn weight_grad<T: Real>(g: &ConvGeom, xs: &[T], gs: &[T], dw: &mut [T]) {
    let (np, kk, o) = (g.pixels(), g.patch(), g.c_out);
    let img = g.c_in * g.h * g.w;
    let partials: Vec<Vec<T>> = gs
        .par_chunks(DW_GROUP * o * np)
        .zip(xs.par_chunks(DW_GROUP * img))
        .map(|(gg, xg)| {
            let mut part = vec![T::zero(); kk * o];
            let mut gt = vec![T::zero(); np * o];
            let (mut ph, mut cb) = (phase_scratch(g), vec![T::zero(); kk * np]);
            for (gb, xb) in gg.chunks_exact(o * np).zip(xg.chunks_exact(img)) {
                im2col(g, xb, &mut ph, &mut cb);
                transpose(gb, o, np, &mut gt);
                gemm_rows_acc(&cb, &gt, &mut part, kk, np, o);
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

    /// For every stride, padding and width (odd widths give phases of unequal length, widths
    /// below the stride empty ones), each column `i` of row `r` lands at `phase_pos(i + pad)` of
    /// padded row `r + pad`, every other place of the padded layout is zero, and
    /// `from_padded_phases` undoes `to_padded_phases`.
    #[test]
    fn the_padded_phase_layout_places_every_column_and_inverts() {
        for stride in 1..=4 {
            for pad in 0..=3 {
                for w in 1..=11 {
                    let g = ConvGeom::new(&[1, 2, 3, w], &[1, 2, 1, 1], stride, pad).unwrap();
                    let (hp, wp) = g.padded();
                    let x: Vec<f64> = (0..2 * 3 * w).map(|i| i as f64 + 1.0).collect();
                    let mut ph = vec![f64::NAN; 2 * hp * wp];
                    to_padded_phases(&g, &x, &mut ph);
                    let mut expect = vec![0.0; ph.len()];
                    for c in 0..2 {
                        for r in 0..3 {
                            for i in 0..w {
                                expect[(c * hp + r + pad) * wp + g.phase_pos(i + pad)] = x[(c * 3 + r) * w + i];
                            }
                        }
                    }
                    assert_eq!(ph, expect, "stride {stride}, pad {pad}, width {w}");
                    let mut back = vec![f64::NAN; x.len()];
                    from_padded_phases(&g, &ph, &mut back);
                    assert_eq!(back, x, "stride {stride}, pad {pad}, width {w}");
                }
            }
        }
    }
}
