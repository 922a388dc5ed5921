//! The forward matrix product of the engine's own: `C = A B` for row-major `A [m, k]`,
//! `B [k, n]`, `C [m, n]`, with every output element summed the same way whatever the shapes.
//!
//! Each `C[i, j]` is one fused multiply-add chain over `k` in order,
//! `c = fma(A[i, k-1], B[k-1, j], ... fma(A[i, 1], B[1, j], A[i, 0] B[0, j]))`, never split or
//! reassociated. So a row of `C` depends only on its row of `A` and on `B`: it is bit-identical
//! whether the product has 1 row or 10,000, whichever tile, thread or instruction set computed it.
//! That is what lets a rollout run the policy on 15 states and the PPO update on 64 and still see
//! exactly the same numbers for the same state (the first update's probability ratio is exactly
//! 1), while a batch-1 product skips the repacking a general GEMM library does for every call.
//!
//! Arithmetic is tiled: an `MR x NR` block of `C` (8 rows by 32 columns, two AVX-512 vectors of
//! `f32`) stays in registers while the loop walks `k`, loading one row slice of `B` and
//! broadcasting one element of each `A` row per step. `B` is read in place, not packed: the
//! engine's right operands are weights of at most a few MiB, and a tile's 32 columns of `B`
//! stay in cache across all row tiles. The kernel is plain Rust over fixed-size arrays and
//! `mul_add`, compiled three times: for AVX-512, for AVX2 + FMA, and portably (where `mul_add`
//! is a correctly rounded software FMA, so even that path gives the same bits). Threads split
//! `C` into blocks of whole tiles ([`gemm_rows`]), which changes no element's sum.

use super::scalar::Real;

/// Columns of a register tile.
const NR: usize = 32;
/// Rows of a register tile.
const MR: usize = 8;
/// Below this many multiply-adds a product runs on the calling thread.
const MIN_PARALLEL_WORK: usize = 1 << 17;

/// Which compiled copy of the kernel runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Isa {
    /// AVX-512F (with FMA).
    Avx512,
    /// AVX2 with FMA.
    Avx2,
    /// Portable Rust (`mul_add` may be a software FMA).
    Portable,
}

impl Isa {
    /// The best copy this CPU runs.
    pub(crate) fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }
}

/// `c = a b` with `a [m, k]`, `b [k, n]`, `c [m, n]`, all row-major and contiguous; `c` is
/// overwritten. Splits across the current rayon pool when the product is large enough.
pub fn gemm_rows<T: Real>(a: &[T], b: &[T], c: &mut [T], m: usize, k: usize, n: usize) {
    assert!(a.len() == m * k && b.len() == k * n && c.len() == m * n, "gemm_rows: slice lengths do not match shapes");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        c.iter_mut().for_each(|x| *x = T::zero());
        return;
    }
    let isa = Isa::detect();
    let out = Out { ptr: c.as_mut_ptr(), n };
    let threads = rayon::current_num_threads();
    if threads == 1 || m * n * k < MIN_PARALLEL_WORK {
        serial(isa, a, b, out, m, k, 0, n);
    } else {
        // About four blocks per thread: enough for work stealing to even out, few enough that
        // each block still streams a long run of rows through one panel of `b`.
        let leaf = (m * n * k / (4 * threads)).max(MIN_PARALLEL_WORK);
        split(isa, a, b, out, m, k, 0, n, leaf);
    }
}

/// Where results go: the first element of the rows being computed, and the row length `n`.
/// A raw pointer because parallel halves of a column split write disjoint parts of the same
/// rows, which two `&mut` slices could not express.
#[derive(Clone, Copy)]
struct Out<T> {
    ptr: *mut T,
    n: usize,
}

// SAFETY: `Out` is only handed to blocks that write disjoint elements (see `split`), and the
// `&mut [T]` it came from outlives every one of them (`rayon::join` returns after both halves).
unsafe impl<T: Send> Send for Out<T> {}
// SAFETY: as above.
unsafe impl<T: Sync> Sync for Out<T> {}

impl<T: Copy> Out<T> {
    /// The rows from row `i` on.
    fn rows_from(self, i: usize) -> Out<T> {
        // SAFETY: callers stay within the `m` rows of the `c` this came from.
        Out { ptr: unsafe { self.ptr.add(i * self.n) }, n: self.n }
    }

    /// Writes `vals` at row `r`, column `j`.
    #[inline(always)]
    fn write(self, r: usize, j: usize, vals: &[T]) {
        // SAFETY: every caller writes inside the block of rows and columns it owns, which lies
        // inside `c`; no other thread writes those elements.
        unsafe { std::ptr::copy_nonoverlapping(vals.as_ptr(), self.ptr.add(r * self.n + j), vals.len()) }
    }
}

/// Halves the block of rows (or, when there are few rows, of columns) of `c` until blocks are
/// small, running the halves with `rayon::join`. Cuts fall on tile boundaries.
#[allow(clippy::too_many_arguments)]
fn split<T: Real>(isa: Isa, a: &[T], b: &[T], c: Out<T>, m: usize, k: usize, j0: usize, j1: usize, leaf: usize) {
    let cols = j1 - j0;
    if m * cols * k <= leaf || (m <= MR && cols <= NR) {
        serial(isa, a, b, c, m, k, j0, j1);
    } else if m > MR && (m >= cols || cols <= NR) {
        let mid = (m / 2).div_ceil(MR) * MR;
        let (a1, a2) = a.split_at(mid * k);
        let c2 = c.rows_from(mid);
        rayon::join(|| split(isa, a1, b, c, mid, k, j0, j1, leaf), || split(isa, a2, b, c2, m - mid, k, j0, j1, leaf));
    } else {
        let mid = j0 + (cols / 2).div_ceil(NR) * NR;
        rayon::join(|| split(isa, a, b, c, m, k, j0, mid, leaf), || split(isa, a, b, c, m, k, mid, j1, leaf));
    }
}

/// Columns `j0..j1` of `m` rows of `c = a b` on this thread, with the chosen copy of the kernel.
#[allow(clippy::too_many_arguments)]
fn serial<T: Real>(isa: Isa, a: &[T], b: &[T], c: Out<T>, m: usize, k: usize, j0: usize, j1: usize) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            if let (Some(a), Some(b), Some(c)) = (as_f32(a), as_f32(b), Out::as_f32(c)) {
                // SAFETY: `Isa::detect` found AVX-512F and FMA on this CPU.
                unsafe { serial_avx512_f32(a, b, c, m, k, j0, j1) }
            } else {
                // SAFETY: as above.
                unsafe { serial_avx512(a, b, c, m, k, j0, j1) }
            }
        }
        // SAFETY: `Isa::detect` found AVX2 and FMA on this CPU.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { serial_avx2(a, b, c, m, k, j0, j1) },
        _ => blocks::<T, Chain>(a, b, c, m, k, j0, j1),
    }
}

/// `x` as `f32`s, when `T` is `f32`.
fn as_f32<T: Real>(x: &[T]) -> Option<&[f32]> {
    (std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>())
        // SAFETY: `T` is `f32`, so the cast changes nothing.
        .then(|| unsafe { std::slice::from_raw_parts(x.as_ptr().cast::<f32>(), x.len()) })
}

impl<T: Real> Out<T> {
    /// `self` as `f32`s, when `T` is `f32`.
    fn as_f32(self) -> Option<Out<f32>> {
        (std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>())
            .then(|| Out { ptr: self.ptr.cast::<f32>(), n: self.n })
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn serial_avx512_f32(a: &[f32], b: &[f32], c: Out<f32>, m: usize, k: usize, j0: usize, j1: usize) {
    blocks::<f32, avx512::F32>(a, b, c, m, k, j0, j1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn serial_avx512<T: Real>(a: &[T], b: &[T], c: Out<T>, m: usize, k: usize, j0: usize, j1: usize) {
    blocks::<T, Chain>(a, b, c, m, k, j0, j1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn serial_avx2<T: Real>(a: &[T], b: &[T], c: Out<T>, m: usize, k: usize, j0: usize, j1: usize) {
    blocks::<T, Chain>(a, b, c, m, k, j0, j1)
}

/// A register-tile kernel: one `R x W` block of `c` at columns `j..j + W` (rows of `a` from its
/// start), every element the in-order FMA chain over `k`.
trait Tiles<T> {
    /// Computes and writes the tile.
    fn tile<const R: usize, const W: usize>(a: &[T], b: &[T], c: Out<T>, k: usize, j: usize);
}

/// The portable kernel: fixed-size arrays and `mul_add`, which the compiler vectorises for
/// whatever instruction set the calling function was compiled for.
struct Chain;

impl<T: Real> Tiles<T> for Chain {
    #[inline(always)]
    fn tile<const R: usize, const W: usize>(a: &[T], b: &[T], c: Out<T>, k: usize, j: usize) {
        let n = c.n;
        let rows: [&[T]; R] = std::array::from_fn(|r| &a[r * k..(r + 1) * k]);
        let mut acc = [[T::zero(); W]; R];
        for p in 0..k {
            let bp: &[T; W] = b[p * n + j..p * n + j + W].try_into().expect("a full panel row");
            for r in 0..R {
                let av = rows[r][p];
                for q in 0..W {
                    acc[r][q] = av.mul_add(bp[q], acc[r][q]);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            c.write(r, j, row);
        }
    }
}

/// The `f32` AVX-512 kernel, with explicit vector registers: the portable kernel's compiled
/// loop re-reads `b` from memory in every FMA and spills its row pointers, which halves its
/// speed. Same arithmetic, element by element (`_mm512_fmadd_ps` is a fused multiply-add).
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{Out, Tiles};
    use std::arch::x86_64::{
        __m512, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_setzero_ps, _mm512_storeu_ps,
    };

    /// Lanes of a vector.
    const L: usize = 16;
    /// Most vectors per tile row (`W = 128`).
    const MAXV: usize = 8;

    /// Only reached through `serial_avx512_f32`, i.e. on CPUs with AVX-512F.
    pub(super) struct F32;

    impl Tiles<f32> for F32 {
        #[inline(always)]
        fn tile<const R: usize, const W: usize>(a: &[f32], b: &[f32], c: Out<f32>, k: usize, j: usize) {
            let (n, vs) = (c.n, W / L);
            assert!(
                W.is_multiple_of(L) && vs <= MAXV && a.len() >= R * k && b.len() >= (k - 1) * n + j + W,
                "tile bounds"
            );
            // SAFETY: the assert bounds every read of `a` and `b`; `c` is written inside the
            // tile its caller owns; the CPU has AVX-512F (see the type's docs).
            unsafe {
                let mut acc: [[__m512; MAXV]; R] = [[_mm512_setzero_ps(); MAXV]; R];
                let (ap, bp) = (a.as_ptr(), b.as_ptr().add(j));
                for p in 0..k {
                    let brow = bp.add(p * n);
                    let mut bv: [__m512; MAXV] = [_mm512_setzero_ps(); MAXV];
                    for (v, x) in bv.iter_mut().enumerate().take(vs) {
                        *x = _mm512_loadu_ps(brow.add(v * L));
                    }
                    for (r, accr) in acc.iter_mut().enumerate() {
                        let av = _mm512_set1_ps(*ap.add(r * k + p));
                        for v in 0..vs {
                            accr[v] = _mm512_fmadd_ps(av, bv[v], accr[v]);
                        }
                    }
                }
                for (r, accr) in acc.iter().enumerate() {
                    for (v, x) in accr.iter().enumerate().take(vs) {
                        _mm512_storeu_ps(c.ptr.add(r * n + j + v * L), *x);
                    }
                }
            }
        }
    }
}

/// Walks the tiles of columns `j0..j1`: column panels outside, row tiles inside, so one panel
/// of `b` is reused by every row tile while it is in cache. Columns left over after the full
/// panels (fewer than `NR`) go to [`narrow`].
#[inline(always)]
fn blocks<T: Real, K: Tiles<T>>(a: &[T], b: &[T], c: Out<T>, m: usize, k: usize, j0: usize, j1: usize) {
    let mut j = j0;
    while j1 - j >= NR {
        // One or two rows keep too few accumulators busy in a 32-column tile to hide the FMA
        // latency, so they take four panels at a time.
        if m <= 2 && j1 - j >= WIDE {
            for i in 0..m {
                K::tile::<1, WIDE>(&a[i * k..(i + 1) * k], b, c.rows_from(i), k, j);
            }
            j += WIDE;
            continue;
        }
        let mut i = 0;
        while i < m {
            let r = MR.min(m - i);
            let (ai, ci) = (&a[i * k..(i + r) * k], c.rows_from(i));
            match r {
                8 => K::tile::<8, NR>(ai, b, ci, k, j),
                7 => K::tile::<7, NR>(ai, b, ci, k, j),
                6 => K::tile::<6, NR>(ai, b, ci, k, j),
                5 => K::tile::<5, NR>(ai, b, ci, k, j),
                4 => K::tile::<4, NR>(ai, b, ci, k, j),
                3 => K::tile::<3, NR>(ai, b, ci, k, j),
                2 => K::tile::<2, NR>(ai, b, ci, k, j),
                _ => K::tile::<1, NR>(ai, b, ci, k, j),
            }
            i += r;
        }
        j += NR;
    }
    if j < j1 {
        narrow(a, b, c, m, k, j, j1 - j);
    }
}

/// Columns of the one-row tile.
const WIDE: usize = 4 * NR;

/// Rows per block of [`narrow`]: one 16-lane vector of `f32`.
const LANES: usize = 16;
/// Output columns [`narrow`] accumulates at once.
const NARROW_COLS: usize = 8;

/// The last `w < NR` columns, from column `j`: too few to fill a vector, so the vectors run
/// down rows instead. A block of `LANES` rows of `a` is transposed into `at[p][lane]`, and
/// each output column accumulates `at[p] * b[p, q]` over `p` in order: the same chain per
/// element as the tiles.
#[inline(always)]
fn narrow<T: Real>(a: &[T], b: &[T], c: Out<T>, m: usize, k: usize, j: usize, w: usize) {
    let mut at = vec![[T::zero(); LANES]; k];
    let mut i = 0;
    while i < m {
        let r = LANES.min(m - i);
        for (l, row) in a[i * k..(i + r) * k].chunks_exact(k).enumerate() {
            for (p, &v) in row.iter().enumerate() {
                at[p][l] = v;
            }
        }
        let mut q = 0;
        while q < w {
            let qw = NARROW_COLS.min(w - q);
            let ci = c.rows_from(i);
            match qw {
                8 => narrow_block::<T, 8>(&at, b, ci, r, j + q),
                7 => narrow_block::<T, 7>(&at, b, ci, r, j + q),
                6 => narrow_block::<T, 6>(&at, b, ci, r, j + q),
                5 => narrow_block::<T, 5>(&at, b, ci, r, j + q),
                4 => narrow_block::<T, 4>(&at, b, ci, r, j + q),
                3 => narrow_block::<T, 3>(&at, b, ci, r, j + q),
                2 => narrow_block::<T, 2>(&at, b, ci, r, j + q),
                _ => narrow_block::<T, 1>(&at, b, ci, r, j + q),
            }
            q += qw;
        }
        i += r;
    }
}

/// `Q` output columns from column `j` for the first `r` of a block of transposed rows `at`
/// (`Q` is a constant so the accumulators stay in registers).
#[inline(always)]
fn narrow_block<T: Real, const Q: usize>(at: &[[T; LANES]], b: &[T], c: Out<T>, r: usize, j: usize) {
    let n = c.n;
    let mut acc = [[T::zero(); LANES]; Q];
    for (p, ap) in at.iter().enumerate() {
        let bp: &[T; Q] = b[p * n + j..p * n + j + Q].try_into().expect("Q columns");
        for q in 0..Q {
            for l in 0..LANES {
                acc[q][l] = ap[l].mul_add(bp[q], acc[q][l]);
            }
        }
    }
    // `l` picks a lane across all `Q` accumulators, so there is no single slice to iterate.
    #[allow(clippy::needless_range_loop)]
    for l in 0..r {
        let vals: [T; Q] = std::array::from_fn(|q| acc[q][l]);
        c.write(l, j, &vals);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;

    fn data(m: usize, k: usize, n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut g = Gen::new(seed);
        let a = g.uniform(&[m * k], -1.0, 1.0).iter().map(|&v| v as f32).collect();
        let b = g.uniform(&[k * n], -1.0, 1.0).iter().map(|&v| v as f32).collect();
        (a, b)
    }

    fn run(isa: Isa, a: &[f32], b: &[f32], m: usize, k: usize, n: usize, threads: usize) -> Vec<f32> {
        let mut c = vec![f32::NAN; m * n];
        let out = Out { ptr: c.as_mut_ptr(), n };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            if threads == 1 {
                serial(isa, a, b, out, m, k, 0, n)
            } else {
                split(isa, a, b, out, m, k, 0, n, 1 << 12)
            }
        });
        c
    }

    /// Every element is the in-order FMA chain, computed here one element at a time.
    fn chain(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).fold(0.0f32, |acc, p| a[i * k + p].mul_add(b[p * n + j], acc));
            }
        }
        c
    }

    #[test]
    fn every_element_is_the_in_order_fma_chain_on_every_path_and_thread_count() {
        let mut isas = vec![Isa::Portable];
        if Isa::detect() != Isa::Portable {
            isas.push(Isa::detect());
        }
        #[cfg(target_arch = "x86_64")]
        if Isa::detect() == Isa::Avx512 {
            isas.push(Isa::Avx2);
        }
        // Full tiles, ragged row and column tails, a single row, a single column, and sizes big
        // enough that the parallel split cuts rows and columns.
        for (m, k, n) in [(16, 64, 64), (13, 7, 45), (1, 300, 70), (9, 33, 1), (130, 64, 200), (3, 500, 256)] {
            let (a, b) = data(m, k, n, (m * k + n) as u64);
            let want = chain(&a, &b, m, k, n);
            for &isa in &isas {
                for threads in [1, 2, 3] {
                    assert_eq!(run(isa, &a, &b, m, k, n, threads), want, "{m}x{k}x{n} {isa:?} {threads} threads");
                }
            }
        }
    }

    #[test]
    fn a_row_gets_the_same_bits_in_a_product_of_any_height() {
        let (m, k, n) = (37, 96, 80);
        let (a, b) = data(m, k, n, 5);
        let mut all = vec![0.0f32; m * n];
        rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
            .install(|| gemm_rows(&a, &b, &mut all, m, k, n));
        for i in 0..m {
            let mut one = vec![0.0f32; n];
            gemm_rows(&a[i * k..(i + 1) * k], &b, &mut one, 1, k, n);
            assert_eq!(one, all[i * n..(i + 1) * n], "row {i}");
        }
    }

    #[test]
    fn the_product_is_right_in_f64_and_handles_empty_sizes() {
        let (m, k, n) = (11, 19, 35);
        let mut g = Gen::new(2);
        let a = g.uniform(&[m * k], -1.0, 1.0).into_raw_vec_and_offset().0;
        let b = g.uniform(&[k * n], -1.0, 1.0).into_raw_vec_and_offset().0;
        let mut c = vec![0.0; m * n];
        gemm_rows(&a, &b, &mut c, m, k, n);
        for i in 0..m {
            for j in 0..n {
                let want: f64 = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
                assert!((c[i * n + j] - want).abs() < 1e-13, "({i}, {j})");
            }
        }
        let mut c = vec![1.0f64; 6];
        gemm_rows(&[], &[], &mut c, 2, 0, 3);
        assert_eq!(c, vec![0.0; 6], "k = 0 gives zeros");
        gemm_rows::<f64>(&[], &[1.0; 3], &mut [], 0, 1, 3);
    }
}
