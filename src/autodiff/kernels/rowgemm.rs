//! The engine's own matrix kernel: `C = A B` (or `C += A B`) for row-major `B [k, n]` and
//! `C [m, n]`, with `A [m, k]` row-major or read as the transpose of a row-major `[k, m]`, and
//! every output element summed the same way whatever the shapes.
//!
//! Each `C[i, j]` is one fused multiply-add chain over `k` in order,
//! `c = fma(A[i, k-1], B[k-1, j], ... fma(A[i, 1], B[1, j], A[i, 0] B[0, j]))`, never split or
//! reassociated. So a row of `C` depends only on its row of `A` and on `B`: it is bit-identical
//! whether the product has 1 row or 10,000, whichever tile, thread or instruction set computed it.
//! That is what lets a rollout run the policy on 15 states and the PPO update on 64 and still see
//! exactly the same numbers for the same state (the first update's probability ratio is exactly
//! 1), while a batch-1 product skips the repacking a general GEMM library does for every call.
//!
//! Data flow of one product: [`gemm_rows`] (or `_acc`, `_at`) -> `split` (halves of whole tiles
//! across rayon threads, one block per thread) -> `serial` (runs the compiled copy that
//! [`Isa::current`] names) -> `blocks` (inner dimension in blocks of `KC` steps, then column
//! panels, then row tiles) -> one register tile. A tile is an `MR x NR` block of `C` (8 rows by 32 columns, two
//! AVX-512 vectors of `f32`; one or two rows take 128 columns) that stays in registers while the
//! loop walks `k`, loading one row slice of `B` and broadcasting one element of each `A` row per
//! step. Between inner blocks the partial sums are stored and reloaded, which continues the same
//! chain. `B` is read in place, not packed: the right operands are weights or gradients whose
//! block of `KC` rows stays in cache across all row tiles. Columns left over after the full
//! panels run the same tiles on a zero-padded copy of those columns of `B`.
//!
//! The tiles exist three times: plain Rust over fixed-size arrays and `mul_add` (`Chain`),
//! compiled for AVX-512, for AVX2 + FMA and portably; and explicit intrinsics for `f32` on
//! AVX-512 (`avx512::F32`) and on AVX2 (`avx2::F32`, which splits a tile into sub-tiles that fit
//! its 16 registers), because the compiled portable loop re-reads `B` in every FMA. All compute
//! the same chain. Portably `mul_add` may be a correctly rounded software FMA: the same bits, but
//! slow on an x86 CPU without FMA (from before about 2013).

use super::isa::Isa;
use crate::autodiff::scalar::Real;

/// Columns of a register tile.
const NR: usize = 32;
/// Rows of a register tile.
const MR: usize = 8;
/// Below this many multiply-adds (about 10 us of work) a product runs on the calling thread:
/// waking a sleeping rayon worker costs that much, and a batch-1 forward pass is made of such
/// products.
const MIN_PARALLEL_WORK: usize = 1 << 21;

/// `c = a b` with `a [m, k]`, `b [k, n]`, `c [m, n]`, all row-major and contiguous; `c` is
/// overwritten. Splits across the current rayon pool when the product is large enough.
///
/// # Panics
/// If a slice's length is not the product of its shape (a programming error, as for slice
/// indexing; the tape's ops check shapes before they get here).
pub fn gemm_rows<T: Real>(a: &[T], b: &[T], c: &mut [T], m: usize, k: usize, n: usize) {
    assert!(a.len() == m * k, "gemm_rows: a must hold m x k elements");
    run(a, (k, 1), b, c, (m, k, n), false);
}

/// `c += a b`, shapes as in [`gemm_rows`]: each element's chain starts from its old value of `c`
/// instead of from zero.
///
/// # Panics
/// As [`gemm_rows`].
pub fn gemm_rows_acc<T: Real>(a: &[T], b: &[T], c: &mut [T], m: usize, k: usize, n: usize) {
    assert!(a.len() == m * k, "gemm_rows_acc: a must hold m x k elements");
    run(a, (k, 1), b, c, (m, k, n), true);
}

/// `c = at^T b` (or `c += at^T b` when `accumulate`) with `at [k, m]` row-major: the product
/// reads `at` by columns in place, so a weight gradient `x^T g` needs no transposed copy of `x`.
///
/// # Panics
/// As [`gemm_rows`].
pub fn gemm_rows_at<T: Real>(at: &[T], b: &[T], c: &mut [T], m: usize, k: usize, n: usize, accumulate: bool) {
    assert!(at.len() == m * k, "gemm_rows_at: at must hold k x m elements");
    run(at, (1, m), b, c, (m, k, n), accumulate);
}

/// `dst [cols, rows] = src [rows, cols]^T`, in 16 x 16 blocks so both sides stay in cache.
///
/// # Panics
/// If either slice does not hold `rows x cols` elements.
pub fn transpose<T: Real>(src: &[T], rows: usize, cols: usize, dst: &mut [T]) {
    assert!(src.len() == rows * cols && dst.len() == rows * cols, "transpose: lengths do not match");
    const B: usize = 16;
    for i0 in (0..rows).step_by(B) {
        for j0 in (0..cols).step_by(B) {
            for i in i0..(i0 + B).min(rows) {
                for j in j0..(j0 + B).min(cols) {
                    dst[j * rows + i] = src[i * cols + j];
                }
            }
        }
    }
}

/// `a` is read at `a[i rs + p cs]` for row `i`, step `p`.
fn run<T: Real>(
    a: &[T],
    (rs, cs): (usize, usize),
    b: &[T],
    c: &mut [T],
    (m, k, n): (usize, usize, usize),
    accumulate: bool,
) {
    assert!(b.len() == k * n && c.len() == m * n, "gemm_rows: slice lengths do not match shapes");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c.iter_mut().for_each(|x| *x = T::zero());
        }
        return;
    }
    let threads = rayon::current_num_threads();
    // One block per thread: tiles are uniform, and every extra block re-reads all of `b`
    // (for a weight gradient, `b` is the whole batch's output gradient).
    let leaf = (m * n * k).div_ceil(threads).max(MIN_PARALLEL_WORK);
    let job = Job { isa: Isa::current(), k, rs, cs, accumulate, leaf };
    let out = Out { ptr: c.as_mut_ptr(), n };
    if threads == 1 || m * n * k < MIN_PARALLEL_WORK {
        serial(job, a, b, out, m, 0, n);
    } else {
        split(job, a, b, out, m, 0, n);
    }
}

/// What every block of one product shares.
#[derive(Clone, Copy)]
struct Job {
    isa: Isa,
    /// The inner dimension.
    k: usize,
    /// Distance in `a` between rows of the product.
    rs: usize,
    /// Distance in `a` between steps of the inner dimension.
    cs: usize,
    /// Whether chains start from `c` (`c += a b`) rather than zero.
    accumulate: bool,
    /// Multiply-adds below which [`split`] stops halving a block.
    leaf: usize,
}

/// The inner dimension is walked in blocks of this many steps, so the block of `b` that every
/// row tile reads stays in cache. Chains continue across blocks from the stored partial sums,
/// which is the same sequence of FMAs.
const KC: usize = 256;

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

    /// Reads `vals.len()` elements at row `r`, column `j`.
    #[inline(always)]
    fn read(self, r: usize, j: usize, vals: &mut [T]) {
        // SAFETY: as for `write`: inside this block's own rows and columns of `c`.
        unsafe { std::ptr::copy_nonoverlapping(self.ptr.add(r * self.n + j), vals.as_mut_ptr(), vals.len()) }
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
fn split<T: Real>(job: Job, a: &[T], b: &[T], c: Out<T>, m: usize, j0: usize, j1: usize) {
    let cols = j1 - j0;
    if m * cols * job.k <= job.leaf || (m <= MR && cols <= NR) {
        serial(job, a, b, c, m, j0, j1);
    } else if m > MR && (m >= cols || cols <= NR) {
        let mid = (m / 2).div_ceil(MR) * MR;
        let (a2, c2) = (&a[mid * job.rs..], c.rows_from(mid));
        rayon::join(|| split(job, a, b, c, mid, j0, j1), || split(job, a2, b, c2, m - mid, j0, j1));
    } else {
        let mid = j0 + (cols / 2).div_ceil(NR) * NR;
        rayon::join(|| split(job, a, b, c, m, j0, mid), || split(job, a, b, c, m, mid, j1));
    }
}

/// Columns `j0..j1` of `m` rows of `c = a b` on this thread, with the chosen copy of the kernel.
fn serial<T: Real>(job: Job, a: &[T], b: &[T], c: Out<T>, m: usize, j0: usize, j1: usize) {
    match job.isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            if let (Some(a), Some(b), Some(c)) = (as_f32(a), as_f32(b), Out::as_f32(c)) {
                // SAFETY: `Isa::current` is never above `Isa::detect`, which found AVX-512F and FMA.
                unsafe { serial_avx512_f32(job, a, b, c, m, j0, j1) }
            } else {
                // SAFETY: as above.
                unsafe { serial_avx512(job, a, b, c, m, j0, j1) }
            }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            if let (Some(a), Some(b), Some(c)) = (as_f32(a), as_f32(b), Out::as_f32(c)) {
                // SAFETY: `Isa::current` is never above `Isa::detect`, which found AVX2 and FMA.
                unsafe { serial_avx2_f32(job, a, b, c, m, j0, j1) }
            } else {
                // SAFETY: as above.
                unsafe { serial_avx2(job, a, b, c, m, j0, j1) }
            }
        }
        _ => blocks::<T, Chain>(job, a, b, c, m, j0, j1),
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
unsafe fn serial_avx512_f32(job: Job, a: &[f32], b: &[f32], c: Out<f32>, m: usize, j0: usize, j1: usize) {
    blocks::<f32, avx512::F32>(job, a, b, c, m, j0, j1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn serial_avx512<T: Real>(job: Job, a: &[T], b: &[T], c: Out<T>, m: usize, j0: usize, j1: usize) {
    blocks::<T, Chain>(job, a, b, c, m, j0, j1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn serial_avx2_f32(job: Job, a: &[f32], b: &[f32], c: Out<f32>, m: usize, j0: usize, j1: usize) {
    blocks::<f32, avx2::F32>(job, a, b, c, m, j0, j1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn serial_avx2<T: Real>(job: Job, a: &[T], b: &[T], c: Out<T>, m: usize, j0: usize, j1: usize) {
    blocks::<T, Chain>(job, a, b, c, m, j0, j1)
}

/// The left operand as a tile sees it: element `(r, p)` (row `r`, inner step `p`) is
/// `a[r rs + p cs]`, so a row-major `A` (`rs = k`, `cs = 1`) and a transposed one read in place
/// (`rs = 1`, `cs = m`) share every kernel.
#[derive(Clone, Copy)]
struct Lhs<'a, T> {
    a: &'a [T],
    rs: usize,
    cs: usize,
}

impl<'a, T> Lhs<'a, T> {
    /// The operand from row `i` and inner step `p` on.
    fn from(self, i: usize, p: usize) -> Lhs<'a, T> {
        Lhs { a: &self.a[i * self.rs + p * self.cs..], ..self }
    }
}

/// Where a tile lies in the walk over the product: `kc` steps of the inner dimension, at column
/// `j` of `c`, its chains started from zero or, when `load`, from the partial sums in `c`.
#[derive(Clone, Copy)]
struct At {
    kc: usize,
    j: usize,
    load: bool,
}

/// A register-tile kernel: one `R x W` block of `c` at columns `at.j..at.j + W`, over `at.kc`
/// steps of the inner dimension, from the start of `a`; row `p` of `b` is
/// `b[p n + j..p n + j + W]` (`n = c.n`). Chains start from zero, or from `c` when `at.load`.
trait Tiles<T> {
    /// Computes and writes the tile.
    fn tile<const R: usize, const W: usize>(a: Lhs<'_, T>, b: &[T], c: Out<T>, at: At);
}

/// The portable kernel: fixed-size arrays and `mul_add`, which the compiler vectorises for
/// whatever instruction set the calling function was compiled for.
struct Chain;

impl<T: Real> Tiles<T> for Chain {
    #[inline(always)]
    fn tile<const R: usize, const W: usize>(a: Lhs<'_, T>, b: &[T], c: Out<T>, at: At) {
        let (n, At { kc, j, load }) = (c.n, at);
        let mut acc = [[T::zero(); W]; R];
        if load {
            for (r, row) in acc.iter_mut().enumerate() {
                c.read(r, j, row);
            }
        }
        for p in 0..kc {
            let bp: &[T; W] = b[p * n + j..p * n + j + W].try_into().expect("a full panel row");
            for (r, accr) in acc.iter_mut().enumerate() {
                let av = a.a[r * a.rs + p * a.cs];
                for q in 0..W {
                    accr[q] = av.mul_add(bp[q], accr[q]);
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
    use super::{At, Lhs, Out, Tiles};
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
        fn tile<const R: usize, const W: usize>(a: Lhs<'_, f32>, b: &[f32], c: Out<f32>, at: At) {
            let (n, vs, At { kc, j, load }) = (c.n, W / L, at);
            assert!(
                W.is_multiple_of(L)
                    && vs <= MAXV
                    && a.a.len() > (R - 1) * a.rs + (kc - 1) * a.cs
                    && b.len() >= (kc - 1) * n + j + W,
                "tile bounds"
            );
            // SAFETY: the assert bounds every read of `a` and `b`; `c` is written inside the
            // tile its caller owns; the CPU has AVX-512F (see the type's docs).
            unsafe {
                let mut acc: [[__m512; MAXV]; R] = [[_mm512_setzero_ps(); MAXV]; R];
                if load {
                    for (r, accr) in acc.iter_mut().enumerate() {
                        for (v, x) in accr.iter_mut().enumerate().take(vs) {
                            *x = _mm512_loadu_ps(c.ptr.add(r * n + j + v * L));
                        }
                    }
                }
                let (ap, bp) = (a.a.as_ptr(), b.as_ptr().add(j));
                for p in 0..kc {
                    let brow = bp.add(p * n);
                    let mut bv: [__m512; MAXV] = [_mm512_setzero_ps(); MAXV];
                    for (v, x) in bv.iter_mut().enumerate().take(vs) {
                        *x = _mm512_loadu_ps(brow.add(v * L));
                    }
                    for (r, accr) in acc.iter_mut().enumerate() {
                        let av = _mm512_set1_ps(*ap.add(r * a.rs + p * a.cs));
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

/// The `f32` AVX2 kernel, with explicit vector registers, for the same reason as the AVX-512
/// one. AVX2 has 16 vector registers of 8 lanes, too few for a whole `8 x 32` tile (32
/// accumulators), so a tile is computed as sub-tiles of at most 8 accumulators (4 rows by 16
/// columns, 2 rows by 32, or 1 row by 64), each walking all `kc` steps: per step it loads the
/// sub-tile's slice of a `b` row once and broadcasts one element of each of its `a` rows. Each
/// element is still its own in-order FMA chain (`_mm256_fmadd_ps` is a fused multiply-add), so
/// the bits are those of every other copy.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{At, Lhs, Out, Tiles};
    use std::arch::x86_64::{
        __m256, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_setzero_ps, _mm256_storeu_ps,
    };

    /// Lanes of a vector.
    const L: usize = 8;
    /// Accumulators of one sub-tile (half the vector registers; the rest hold `b` and `a`).
    const ACC: usize = 8;

    /// Only reached through `serial_avx2_f32`, i.e. on CPUs with AVX2 and FMA.
    pub(super) struct F32;

    /// Rows `r0..r0 + RS` and vectors `v0..v0 + VS` of the tile at columns `j..`, over `kc` steps.
    ///
    /// # Safety
    /// The caller has bounded every read of `a` and `b` and owns those elements of `c`; the CPU
    /// has AVX2 and FMA.
    #[inline(always)]
    unsafe fn sub<const RS: usize, const VS: usize>(
        a: Lhs<'_, f32>,
        b: &[f32],
        c: Out<f32>,
        at: At,
        r0: usize,
        v0: usize,
    ) {
        let (n, At { kc, j, load }) = (c.n, at);
        let col = j + v0 * L;
        let mut acc: [[__m256; VS]; RS] = [[_mm256_setzero_ps(); VS]; RS];
        if load {
            for (r, accr) in acc.iter_mut().enumerate() {
                for (v, x) in accr.iter_mut().enumerate() {
                    *x = _mm256_loadu_ps(c.ptr.add((r0 + r) * n + col + v * L));
                }
            }
        }
        let (ap, bp) = (a.a.as_ptr().add(r0 * a.rs), b.as_ptr().add(col));
        for p in 0..kc {
            let brow = bp.add(p * n);
            let mut bv: [__m256; VS] = [_mm256_setzero_ps(); VS];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = _mm256_loadu_ps(brow.add(v * L));
            }
            for (r, accr) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*ap.add(r * a.rs + p * a.cs));
                for v in 0..VS {
                    accr[v] = _mm256_fmadd_ps(av, bv[v], accr[v]);
                }
            }
        }
        for (r, accr) in acc.iter().enumerate() {
            for (v, x) in accr.iter().enumerate() {
                _mm256_storeu_ps(c.ptr.add((r0 + r) * n + col + v * L), *x);
            }
        }
    }

    /// Rows `r0..r0 + RS` across all `W / L` vectors of the tile, `VS` vectors at a time.
    ///
    /// # Safety
    /// As [`sub`].
    #[inline(always)]
    unsafe fn rows<const RS: usize, const VS: usize, const W: usize>(
        a: Lhs<'_, f32>,
        b: &[f32],
        c: Out<f32>,
        at: At,
        r0: usize,
    ) {
        let mut v0 = 0;
        while v0 < W / L {
            sub::<RS, VS>(a, b, c, at, r0, v0);
            v0 += VS;
        }
    }

    impl Tiles<f32> for F32 {
        #[inline(always)]
        fn tile<const R: usize, const W: usize>(a: Lhs<'_, f32>, b: &[f32], c: Out<f32>, at: At) {
            let (n, At { kc, j, .. }) = (c.n, at);
            assert!(
                W.is_multiple_of(2 * L)
                    && a.a.len() > (R - 1) * a.rs + (kc - 1) * a.cs
                    && b.len() >= (kc - 1) * n + j + W,
                "tile bounds"
            );
            // SAFETY: the assert bounds every read of `a` and `b` (sub-tiles stay inside the
            // tile's R rows and W columns); `c` is written inside the tile its caller owns; the
            // CPU has AVX2 and FMA (see the type's docs).
            unsafe {
                match R {
                    // One row: up to 64 columns per sub-tile, so 8 chains hide the FMA latency.
                    1 if W.is_multiple_of(ACC * L) => rows::<1, ACC, W>(a, b, c, at, 0),
                    1 if W.is_multiple_of(4 * L) => rows::<1, 4, W>(a, b, c, at, 0),
                    1 => rows::<1, 2, W>(a, b, c, at, 0),
                    2 if W.is_multiple_of(4 * L) => rows::<2, 4, W>(a, b, c, at, 0),
                    2 => rows::<2, 2, W>(a, b, c, at, 0),
                    3 => rows::<3, 2, W>(a, b, c, at, 0),
                    _ => {
                        // Groups of 4 rows by 16 columns, then the 0-3 rows left.
                        let mut r0 = 0;
                        while R - r0 >= 4 {
                            rows::<4, 2, W>(a, b, c, at, r0);
                            r0 += 4;
                        }
                        match R - r0 {
                            3 => rows::<3, 2, W>(a, b, c, at, r0),
                            2 => rows::<2, 2, W>(a, b, c, at, r0),
                            1 => rows::<1, 2, W>(a, b, c, at, r0),
                            _ => {}
                        }
                    }
                }
            }
        }
    }
}

/// Walks the tiles of columns `j0..j1`: column panels outside, row tiles inside, so one panel
/// of `b` is reused by every row tile while it is in cache. Columns left over after the full
/// panels (fewer than `NR`) go to [`narrow`], unless they are exactly half a panel, whose
/// tiles read `b` in place.
#[inline(always)]
fn blocks<T: Real, K: Tiles<T>>(job: Job, a: &[T], b: &[T], c: Out<T>, m: usize, j0: usize, j1: usize) {
    let (k, lhs) = (job.k, Lhs { a, rs: job.rs, cs: job.cs });
    let mut kb = 0;
    while kb < k {
        let kc = KC.min(k - kb);
        let load = job.accumulate || kb > 0;
        let bk = &b[kb * c.n..];
        let mut j = j0;
        while j1 - j >= NR {
            // One or two rows keep too few accumulators busy in a 32-column tile to hide the
            // FMA latency, so they take four panels at a time.
            if m <= 2 && j1 - j >= WIDE {
                for i in 0..m {
                    K::tile::<1, WIDE>(lhs.from(i, kb), bk, c.rows_from(i), At { kc, j, load });
                }
                j += WIDE;
                continue;
            }
            column_panel::<T, K, NR>(lhs, bk, c, m, kb, At { kc, j, load });
            j += NR;
        }
        if j1 - j == NR / 2 {
            // Exactly a half panel left (a weight gradient with 16 output channels): its tiles
            // read `b` in place, without the padded copy below.
            column_panel::<T, K, { NR / 2 }>(lhs, bk, c, m, kb, At { kc, j, load });
        } else if j < j1 {
            let (a0, w) = (lhs.from(0, kb), j1 - j);
            if w <= NR / 2 {
                narrow::<T, K, { NR / 2 }>(a0, bk, c, m, At { kc, j, load }, w);
            } else {
                narrow::<T, K, NR>(a0, bk, c, m, At { kc, j, load }, w);
            }
        }
        kb += kc;
    }
}

/// Every row tile of the `W` columns from column `at.j`, over the inner steps `kb..kb + at.kc`.
#[inline(always)]
fn column_panel<T: Real, K: Tiles<T>, const W: usize>(
    lhs: Lhs<'_, T>,
    bk: &[T],
    c: Out<T>,
    m: usize,
    kb: usize,
    at: At,
) {
    let mut i = 0;
    while i < m {
        let r = MR.min(m - i);
        row_tile::<T, K, W>(r, lhs.from(i, kb), bk, c.rows_from(i), at);
        i += r;
    }
}

/// One tile of `r <= MR` rows and `W` columns: the run-time row count picks the compiled tile.
#[inline(always)]
fn row_tile<T: Real, K: Tiles<T>, const W: usize>(r: usize, a: Lhs<'_, T>, b: &[T], c: Out<T>, at: At) {
    match r {
        8 => K::tile::<8, W>(a, b, c, at),
        7 => K::tile::<7, W>(a, b, c, at),
        6 => K::tile::<6, W>(a, b, c, at),
        5 => K::tile::<5, W>(a, b, c, at),
        4 => K::tile::<4, W>(a, b, c, at),
        3 => K::tile::<3, W>(a, b, c, at),
        2 => K::tile::<2, W>(a, b, c, at),
        _ => K::tile::<1, W>(a, b, c, at),
    }
}

/// Columns of the one-row tile.
const WIDE: usize = 4 * NR;

/// The last `w < NR` columns, from column `at.j`: those columns of `b` are copied into a
/// zero-padded block `W` wide (one or two vectors), the ordinary tiles run on it into a small
/// buffer, and the first `w` columns of each row are copied out. Padding adds lanes, not
/// steps, so every element is still the same in-order chain.
#[inline(always)]
fn narrow<T: Real, K: Tiles<T>, const W: usize>(a: Lhs<'_, T>, b: &[T], c: Out<T>, m: usize, at: At, w: usize) {
    let (n, At { kc, j, load }) = (c.n, at);
    let mut bp = vec![T::zero(); kc * W];
    for (p, row) in bp.chunks_exact_mut(W).enumerate() {
        row[..w].copy_from_slice(&b[p * n + j..p * n + j + w]);
    }
    let mut tmp = [[T::zero(); W]; MR];
    let mut i = 0;
    while i < m {
        let r = MR.min(m - i);
        let ci = c.rows_from(i);
        if load {
            for (l, row) in tmp.iter_mut().enumerate().take(r) {
                ci.read(l, j, &mut row[..w]);
            }
        }
        let t = Out { ptr: tmp.as_mut_ptr().cast::<T>(), n: W };
        row_tile::<T, K, W>(r, a.from(i, 0), &bp, t, At { j: 0, ..at });
        for (l, row) in tmp.iter().enumerate().take(r) {
            ci.write(l, j, &row[..w]);
        }
        i += r;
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
        // Small leaves, so that even these small products split across the threads.
        let job = Job { isa, k, rs: k, cs: 1, accumulate: false, leaf: 1 << 12 };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| if threads == 1 { serial(job, a, b, out, m, 0, n) } else { split(job, a, b, out, m, 0, n) });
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
        // Full tiles, ragged row and column tails, a single row, a single column, exactly half a
        // panel left (alone, and after a full panel), and sizes big enough that the parallel
        // split cuts rows and columns.
        let shapes = [
            (16, 64, 64),
            (13, 7, 45),
            (1, 300, 70),
            (9, 33, 1),
            (11, 300, 16),
            (5, 40, 48),
            (130, 64, 200),
            (3, 500, 256),
        ];
        for (m, k, n) in shapes {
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
    fn accumulating_continues_each_chain_from_the_old_value() {
        // k = 600 crosses two inner blocks; n = 45 has a full panel and a narrow tail.
        for (m, k, n) in [(21, 600, 45), (2, 40, 300)] {
            let (a, b) = data(m, k, n, 9);
            let c0: Vec<f32> = (0..m * n).map(|i| (i % 7) as f32 - 3.0).collect();
            let mut want = c0.clone();
            for i in 0..m {
                for j in 0..n {
                    want[i * n + j] = (0..k).fold(c0[i * n + j], |acc, p| a[i * k + p].mul_add(b[p * n + j], acc));
                }
            }
            let mut c = c0.clone();
            rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap()
                .install(|| gemm_rows_acc(&a, &b, &mut c, m, k, n));
            assert_eq!(c, want, "{m}x{k}x{n}");
        }
    }

    #[test]
    fn the_transposed_left_operand_is_read_in_place() {
        // a^T [m, k] from a [k, m]; m = 21 and n = 45 give ragged tiles, k = 300 two inner blocks.
        for (m, k, n) in [(21, 300, 45), (64, 50, 16), (1, 7, 40)] {
            let ((at, _), (b, _)) = (data(k, m, 1, 3), data(k, n, 1, 4));
            let a: Vec<f32> = (0..m * k).map(|x| at[(x % k) * m + x / k]).collect();
            let want = chain(&a, &b, m, k, n);
            let mut c = vec![f32::NAN; m * n];
            rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap()
                .install(|| gemm_rows_at(&at, &b, &mut c, m, k, n, false));
            assert_eq!(c, want, "{m}x{k}x{n}");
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
