//! The elementwise loops over flat slices, shared by the ops: `y = f(x)`, `y = f(a, b)` with the
//! broadcasts the ops need (a row repeated, an element stretched over a row, a block stretched
//! over middle axes), and gradient accumulation.
//!
//! Every op's values are row-major, so elementwise work is a loop over slices. Large arrays are
//! cut into fixed-size chunks processed by rayon. An elementwise result does not depend on how
//! the array is cut, so this never changes a bit. The closures are generic parameters, so each
//! op gets its own monomorphised loop: the op kind is matched once per call, not once per element.
//! Each loop body runs inside [`super::wide`], which picks its AVX copy.

use rayon::prelude::*;

use super::wide;
use crate::autodiff::scalar::Real;

/// Elements per parallel chunk: large enough to amortise scheduling, small enough to split the
/// arrays of a batch-64 forward pass (10^5..10^6 elements) over two or more threads.
const CHUNK: usize = 1 << 15;

/// `y[i] = f(x[i])`.
pub fn map1<T: Real>(x: &[T], y: &mut [T], f: impl Fn(T) -> T + Sync) {
    debug_assert_eq!(x.len(), y.len());
    let run = |yc: &mut [T], xc: &[T]| wide(|| yc.iter_mut().zip(xc).for_each(|(o, &v)| *o = f(v)));
    if y.len() <= CHUNK {
        run(y, x);
    } else {
        y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(yc, xc)| run(yc, xc));
    }
}

/// `y[i] = f(a[i], b[i])`.
pub fn map2<T: Real>(a: &[T], b: &[T], y: &mut [T], f: impl Fn(T, T) -> T + Sync) {
    debug_assert!(a.len() == y.len() && b.len() == y.len());
    let run = |yc: &mut [T], ac: &[T], bc: &[T]| {
        wide(|| yc.iter_mut().zip(ac.iter().zip(bc)).for_each(|(o, (&p, &q))| *o = f(p, q)))
    };
    if y.len() <= CHUNK {
        run(y, a, b);
    } else {
        y.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
            .for_each(|(yc, (ac, bc))| run(yc, ac, bc));
    }
}

/// `y[i] = f(a[i], b[i], c[i])`.
pub fn map3<T: Real>(a: &[T], b: &[T], c: &[T], y: &mut [T], f: impl Fn(T, T, T) -> T + Sync) {
    debug_assert!(a.len() == y.len() && b.len() == y.len() && c.len() == y.len());
    let run = |yc: &mut [T], ac: &[T], bc: &[T], cc: &[T]| {
        wide(|| {
            for i in 0..yc.len() {
                yc[i] = f(ac[i], bc[i], cc[i]);
            }
        })
    };
    if y.len() <= CHUNK {
        run(y, a, b, c);
    } else {
        y.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK))
            .zip(b.par_chunks(CHUNK).zip(c.par_chunks(CHUNK)))
            .for_each(|((yc, ac), (bc, cc))| run(yc, ac, bc, cc));
    }
}

/// `y[i] = f(a[i], b[i % b.len()])`: `b` repeats along `a` (broadcast over leading axes,
/// such as a bias row added to every row). `a.len()` must be a multiple of `b.len()`.
pub fn map2_cycle<T: Real>(a: &[T], b: &[T], y: &mut [T], f: impl Fn(T, T) -> T + Sync) {
    let n = b.len();
    debug_assert!(n > 0 && a.len().is_multiple_of(n) && a.len() == y.len());
    // Chunks of whole repetitions, so each chunk starts at b[0].
    let chunk = (CHUNK / n).max(1) * n;
    let run = |yc: &mut [T], ac: &[T]| {
        wide(|| {
            for (yr, ar) in yc.chunks_exact_mut(n).zip(ac.chunks_exact(n)) {
                for i in 0..n {
                    yr[i] = f(ar[i], b[i]);
                }
            }
        })
    };
    if y.len() <= chunk {
        run(y, a);
    } else {
        y.par_chunks_mut(chunk).zip(a.par_chunks(chunk)).for_each(|(yc, ac)| run(yc, ac));
    }
}

/// `y[i] = f(a[i], b[i / inner])`: each element of `b` is stretched over `inner` consecutive
/// elements of `a` (broadcast over trailing axes, such as a per-row scale).
pub fn map2_stretch<T: Real>(a: &[T], b: &[T], inner: usize, y: &mut [T], f: impl Fn(T, T) -> T + Sync) {
    debug_assert!(inner > 0 && a.len() == b.len() * inner && a.len() == y.len());
    let rows = (CHUNK / inner).max(1);
    let run = |yc: &mut [T], ac: &[T], bc: &[T]| {
        wide(|| {
            for ((yr, ar), &bv) in yc.chunks_exact_mut(inner).zip(ac.chunks_exact(inner)).zip(bc) {
                for i in 0..inner {
                    yr[i] = f(ar[i], bv);
                }
            }
        })
    };
    if y.len() <= rows * inner {
        run(y, a, b);
    } else {
        y.par_chunks_mut(rows * inner)
            .zip(a.par_chunks(rows * inner).zip(b.par_chunks(rows)))
            .for_each(|(yc, (ac, bc))| run(yc, ac, bc));
    }
}

/// `y[i] = f(a[i], b[(i / (mid inner)) inner + i % inner])`: `b` is stretched over a block of
/// middle axes of length `mid`, followed by `inner` elements that both share.
pub fn map2_middle<T: Real>(a: &[T], b: &[T], mid: usize, inner: usize, y: &mut [T], f: impl Fn(T, T) -> T + Sync) {
    let block = mid * inner;
    debug_assert!(inner > 0 && mid > 0 && a.len() == y.len() && a.len() == b.len() * mid);
    let run = |yc: &mut [T], ac: &[T], bc: &[T]| {
        wide(|| {
            for ((yb, ab), bb) in yc.chunks_exact_mut(block).zip(ac.chunks_exact(block)).zip(bc.chunks_exact(inner)) {
                for (yr, ar) in yb.chunks_exact_mut(inner).zip(ab.chunks_exact(inner)) {
                    for i in 0..inner {
                        yr[i] = f(ar[i], bb[i]);
                    }
                }
            }
        })
    };
    let blocks = (CHUNK / block).max(1);
    if y.len() <= blocks * block {
        run(y, a, b);
    } else {
        y.par_chunks_mut(blocks * block)
            .zip(a.par_chunks(blocks * block).zip(b.par_chunks(blocks * inner)))
            .for_each(|(yc, (ac, bc))| run(yc, ac, bc));
    }
}

/// `a[i] += b[i]` (gradient accumulation).
pub fn add_assign<T: Real>(a: &mut [T], b: &[T]) {
    debug_assert_eq!(a.len(), b.len());
    let run = |ac: &mut [T], bc: &[T]| wide(|| ac.iter_mut().zip(bc).for_each(|(x, &y)| *x += y));
    if a.len() <= CHUNK {
        run(a, b);
    } else {
        a.par_chunks_mut(CHUNK).zip(b.par_chunks(CHUNK)).for_each(|(ac, bc)| run(ac, bc));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    /// The loops run through `wide` (the AVX-512 copy on this CPU, when it has one); each
    /// element must equal the same function applied one element at a time outside it.
    #[test]
    fn the_wide_copy_computes_every_element_exactly_as_the_scalar_code() {
        let x: Vec<f32> = Gen::new(8).uniform(&[100_003], -40.0, 40.0).iter().map(|&v| v as f32).collect();
        let z: Vec<f32> = x.iter().rev().copied().collect();
        type Unary = fn(f32) -> f32;
        let unary: [(&str, Unary); 4] = [
            ("exp", |v| v.exp_fast()),
            ("tanh", |v| v.tanh_fast()),
            ("elu", |v| if v > 0.0 { v } else { v.min(0.0).exp_fast() - 1.0 }),
            ("sqrt-div", |v| v.abs().sqrt() / (1.0 + v * v)),
        ];
        for (name, f) in unary {
            let mut y = vec![0.0f32; x.len()];
            map1(&x, &mut y, f);
            let want: Vec<u32> = x.iter().map(|&v| f(v).to_bits()).collect();
            assert!(y.iter().map(|v| v.to_bits()).eq(want), "{name}");
        }
        let mut y = vec![0.0f32; x.len()];
        map2(&x, &z, &mut y, |p, q| p * q + p / (q.abs() + 1.0));
        assert!(y
            .iter()
            .zip(x.iter().zip(&z))
            .all(|(o, (&p, &q))| o.to_bits() == (p * q + p / (q.abs() + 1.0)).to_bits()));
    }
}
