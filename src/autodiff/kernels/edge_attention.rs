//! The fast path of [`Tape::edge_attention`](crate::autodiff::Tape::edge_attention): the op
//! ([`crate::autodiff::ops::edge_attention`], with the formulas and the plain-tensor reference)
//! checks shapes, keeps what backward needs and calls `forward`, `backward`,
//! `sum_by_sender` and `to_edge_order` (crate-internal); how the work is laid out and split across threads
//! lives here.
//!
//! Edges are grouped by receiving node into a CSR with a stable counting sort (edge order kept
//! within a node). Forward walks the receiving nodes in fixed chunks of [`NODE_CHUNK`] nodes,
//! chunks in parallel: per node it forms `z_k` of its incoming edges in a small scratch buffer,
//! scores, normalises and sums them, so no `[E, D]` tensor is ever materialised. Only `alpha` (in
//! CSR order, `[E, H]`) and the CSR are saved; backward recomputes `z_k` (cheaper than saving and
//! re-reading `E D` values). Backward walks the same chunks: `dzi` rows, `de` and the per-chunk
//! partial sums of `dwe` and `da` come out of that pass; `dz` is kept in an `[E, D]` buffer only
//! when `zj` wants a gradient, and `dzj` is then summed per sending node over a second, stable
//! grouping by `src`. Partial sums are combined in chunk order and the chunks never depend on
//! the thread count, so every bit of every result is the same for any number of threads.

use rayon::prelude::*;

use crate::autodiff::scalar::Real;

/// Receiving nodes per parallel chunk. A constant (never derived from the thread count) so
/// chunk boundaries, and with them the order of every partial sum, are the same on any machine.
/// At about three edges per node, 64 nodes are ~200 edges: enough work to amortise a task.
pub const NODE_CHUNK: usize = 64;

/// Below this many edges the chunks run one after another on the calling thread: waking a
/// rayon worker costs more than a small graph's whole pass. The chunks and their order are the
/// same either way, so this changes no bit.
const MIN_PARALLEL_EDGES: usize = 4096;

/// The least number of chunks per rayon task: all of them (so no split) for small graphs.
fn min_chunks_per_task(num_edges: usize, chunks: usize) -> usize {
    if num_edges < MIN_PARALLEL_EDGES {
        chunks.max(1)
    } else {
        1
    }
}

/// Edges grouped by a key (a node id): the edges of key `i` are
/// `order[offsets[i]..offsets[i + 1]]`, in their original order.
#[derive(Debug, Clone)]
pub(crate) struct Csr {
    /// `offsets[i]..offsets[i + 1]` are key `i`'s positions in `order` (`num + 1` entries).
    pub offsets: Vec<usize>,
    /// The grouped items (edge ids), key after key.
    pub order: Vec<usize>,
}

impl Csr {
    /// Stable counting sort of `0..keys.len()` by `keys` (each `< num`).
    pub fn group(keys: impl Iterator<Item = usize> + Clone, num: usize) -> Csr {
        let mut offsets = vec![0usize; num + 1];
        for k in keys.clone() {
            offsets[k + 1] += 1;
        }
        for i in 0..num {
            offsets[i + 1] += offsets[i];
        }
        let mut next = offsets[..num].to_vec();
        let mut order = vec![0usize; offsets[num]];
        for (p, k) in keys.enumerate() {
            order[next[k]] = p;
            next[k] += 1;
        }
        Csr { offsets, order }
    }

    /// The CSR positions of the edges of keys `lo..hi`.
    pub fn span(&self, lo: usize, hi: usize) -> std::ops::Range<usize> {
        self.offsets[lo]..self.offsets[hi]
    }
}

/// The sizes of one call, validated.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dims {
    /// Nodes N.
    pub n: usize,
    /// Width D of `zi`, `zj` and the output.
    pub d: usize,
    /// Edge-feature width De.
    pub de: usize,
    /// Heads H.
    pub heads: usize,
    /// Columns per head, `D / H`.
    pub dh: usize,
}

/// The inputs' values as flat row-major slices.
pub(crate) struct Inputs<'a, T> {
    /// `[N, D]`, the receiver projections.
    pub zi: &'a [T],
    /// `[N, D]`, the sender projections.
    pub zj: &'a [T],
    /// `[E, De]`, the edge features.
    pub e: &'a [T],
    /// `[De, D]`, the edge projection.
    pub we: &'a [T],
    /// `[H, dh]`, the attention vectors.
    pub a: &'a [T],
    /// The sender of each edge.
    pub src: &'a [usize],
    /// The sizes.
    pub dims: Dims,
    /// LeakyReLU's negative slope.
    pub slope: T,
}

impl<T: Real> Inputs<'_, T> {
    /// `z = zi[i] + zj[src_k] + e_k we` into `z` (`D` values). Forward and backward both call
    /// this, so backward's recomputed `z` has the forward's bits.
    #[inline(always)]
    fn edge_z(&self, z: &mut [T], i: usize, k: usize) {
        // `z.len()` is `D`; taken from the slice so a caller whose width is a constant passes
        // it on to the loops below.
        let (d, de) = (z.len(), self.dims.de);
        let zi = &self.zi[i * d..][..d];
        let zj = &self.zj[self.src[k] * d..][..d];
        let (e, we) = (&self.e[k * de..][..de], self.we);
        // One fused pass for the usual narrow edge features (3 in the model) instead of one
        // pass per row of `we`; every branch sums in the same order.
        match de {
            1 => project::<T, 1>(z, zi, zj, e, we),
            2 => project::<T, 2>(z, zi, zj, e, we),
            3 => project::<T, 3>(z, zi, zj, e, we),
            4 => project::<T, 4>(z, zi, zj, e, we),
            _ => {
                project::<T, 0>(z, zi, zj, e, we);
                for (r, &ev) in e.iter().enumerate() {
                    z.iter_mut().zip(&we[r * d..][..d]).for_each(|(o, &w)| *o += ev * w);
                }
            }
        }
    }
}

/// `z = (zi + zj) + e[0] we[0] + ... + e[R-1] we[R-1]` in one pass (`R` a constant, so the
/// rows are unrolled and the column loop vectorises).
#[inline(always)]
fn project<T: Real, const R: usize>(z: &mut [T], zi: &[T], zj: &[T], e: &[T], we: &[T]) {
    let d = z.len();
    let ev: [T; R] = std::array::from_fn(|r| e[r]);
    let rows: [&[T]; R] = std::array::from_fn(|r| &we[r * d..][..d]);
    let (zi, zj) = (&zi[..d], &zj[..d]);
    for c in 0..d {
        let mut v = zi[c] + zj[c];
        for r in 0..R {
            v += ev[r] * rows[r][c];
        }
        z[c] = v;
    }
}

/// LeakyReLU.
#[inline(always)]
fn lrelu<T: Real>(x: T, slope: T) -> T {
    if x > T::zero() {
        x
    } else {
        slope * x
    }
}

/// `sum_i f(x[i], y[i])` over the common length, with four independent accumulators (one
/// SSE register of f32; measured faster here than eight), so the adds do not form a single
/// chain of dependent operations. The order depends on the length alone, so the result is
/// deterministic.
#[inline(always)]
fn sum_pairs<T: Real>(x: &[T], y: &[T], f: impl Fn(T, T) -> T) -> T {
    let n = x.len().min(y.len());
    let full = n - n % 4;
    let mut acc = [T::zero(); 4];
    for (p, q) in x[..full].chunks_exact(4).zip(y[..full].chunks_exact(4)) {
        for j in 0..4 {
            acc[j] += f(p[j], q[j]);
        }
    }
    let mut tail = T::zero();
    for c in full..n {
        tail += f(x[c], y[c]);
    }
    ((acc[0] + acc[2]) + (acc[1] + acc[3])) + tail
}

/// `sum x[i] y[i]`.
#[inline(always)]
fn dot<T: Real>(x: &[T], y: &[T]) -> T {
    sum_pairs(x, y, |p, q| p * q)
}

/// Cuts `buf` into consecutive pieces of the given lengths (which must sum to its length).
fn split_by<T>(mut buf: &mut [T], lens: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    let mut out = Vec::new();
    for len in lens {
        let (head, rest) = std::mem::take(&mut buf).split_at_mut(len);
        out.push(head);
        buf = rest;
    }
    debug_assert!(buf.is_empty(), "the pieces cover the buffer");
    out
}

/// The node range `lo..hi` of chunk `c` of `n` nodes.
fn chunk_nodes(c: usize, n: usize) -> (usize, usize) {
    (c * NODE_CHUNK, ((c + 1) * NODE_CHUNK).min(n))
}

/// The head layout as a loop sees it: `H` heads of `DH` columns. [`Fixed`] makes both
/// compile-time constants (the layers' 4 heads of 16), so the per-head loops unroll and
/// vectorise with no remainder; [`Given`] carries any other layout. Both run the same loops
/// in the same order, so the bits do not depend on which one ran. Forward uses it (its pass
/// ran about 15 % faster); backward does not, as its constant-layout copy measured slower.
trait Heads: Copy {
    /// Heads `H`.
    fn heads(self) -> usize;
    /// Columns per head.
    fn dh(self) -> usize;
}

/// `H` heads of `DH` columns, known to the compiler.
#[derive(Clone, Copy)]
struct Fixed<const H: usize, const DH: usize>;

impl<const H: usize, const DH: usize> Heads for Fixed<H, DH> {
    #[inline(always)]
    fn heads(self) -> usize {
        H
    }
    #[inline(always)]
    fn dh(self) -> usize {
        DH
    }
}

/// A head layout known only at run time.
#[derive(Clone, Copy)]
struct Given {
    heads: usize,
    dh: usize,
}

impl Heads for Given {
    #[inline(always)]
    fn heads(self) -> usize {
        self.heads
    }
    #[inline(always)]
    fn dh(self) -> usize {
        self.dh
    }
}

wide_fn! {
    /// Forward of the receiving nodes `lo..hi`: their output rows `agg` (zero on entry) and the
    /// attention of their edges, `alpha` (CSR order, from position `csr.offsets[lo]`).
    fn forward_chunk<T: Real>(x: &Inputs<'_, T>, csr: &Csr, lo: usize, hi: usize, agg: &mut [T], alpha: &mut [T]) {
        let Dims { heads, dh, .. } = x.dims;
        match (heads, dh) {
            (4, 16) => forward_nodes(Fixed::<4, 16>, x, csr, lo, hi, agg, alpha),
            _ => forward_nodes(Given { heads, dh }, x, csr, lo, hi, agg, alpha),
        }
    }
}

/// [`forward_chunk`]'s loops for the head layout `hs`.
#[inline(always)]
fn forward_nodes<T: Real>(
    hs: impl Heads,
    x: &Inputs<'_, T>,
    csr: &Csr,
    lo: usize,
    hi: usize,
    agg: &mut [T],
    alpha: &mut [T],
) {
    let (heads, dh) = (hs.heads(), hs.dh());
    let d = heads * dh;
    let base = csr.offsets[lo];
    // z of the current node's incoming edges, one row per edge: the scores need all of them
    // before the weights (and so the sum) are known.
    let mut z: Vec<T> = Vec::new();
    for i in lo..hi {
        let edges = &csr.order[csr.offsets[i]..csr.offsets[i + 1]];
        let p0 = csr.offsets[i] - base;
        let w = &mut alpha[p0 * heads..(p0 + edges.len()) * heads];
        z.resize(edges.len() * d, T::zero());
        for (j, &k) in edges.iter().enumerate() {
            let zk = &mut z[j * d..(j + 1) * d];
            x.edge_z(zk, i, k);
            for h in 0..heads {
                let (ah, zh) = (&x.a[h * dh..][..dh], &zk[h * dh..][..dh]);
                w[j * heads + h] = sum_pairs(ah, zh, |av, zv| av * lrelu(zv, x.slope));
            }
        }
        // Softmax per head over this node's edges, max-subtracted so exp never overflows.
        for h in 0..heads {
            let mut m = T::neg_infinity();
            for j in 0..edges.len() {
                let v = w[j * heads + h];
                m = if v > m { v } else { m };
            }
            let mut den = T::zero();
            for j in 0..edges.len() {
                // libm's exp: a strided scalar loop, where one call beats the polynomial.
                let v = (w[j * heads + h] - m).exp();
                w[j * heads + h] = v;
                den += v;
            }
            let inv = T::one() / den;
            for j in 0..edges.len() {
                w[j * heads + h] *= inv;
            }
        }
        let out = &mut agg[(i - lo) * d..(i - lo + 1) * d];
        for j in 0..edges.len() {
            let zk = &z[j * d..(j + 1) * d];
            for ((o, zh), &al) in out.chunks_exact_mut(dh).zip(zk.chunks_exact(dh)).zip(&w[j * heads..]) {
                o.iter_mut().zip(zh).for_each(|(o, &v)| *o += al * v);
            }
        }
    }
}

/// What the backward reads besides the inputs: the output `y` and its gradient `g` (both
/// `[N, D]`), and the forward's weights `alpha` in CSR order (`[E, H]`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Upstream<'a, T> {
    /// The forward's output.
    pub y: &'a [T],
    /// The output's gradient.
    pub g: &'a [T],
    /// The attention weights, in CSR order.
    pub alpha: &'a [T],
}

/// Which inputs want a gradient.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Wants {
    /// `zi`.
    pub zi: bool,
    /// `zj`.
    pub zj: bool,
    /// `e`.
    pub e: bool,
    /// `we`.
    pub we: bool,
    /// `a`.
    pub a: bool,
}

/// One backward chunk's slices of the per-row results (each empty when not wanted).
struct ChunkOut<'s, T> {
    /// The `dzi` rows of the chunk's nodes (accumulated into: they are the gradient slot).
    dzi: &'s mut [T],
    /// `dz` of the chunk's edges in CSR order, for `dzj`.
    dz: &'s mut [T],
    /// `de` of the chunk's edges in CSR order.
    de: &'s mut [T],
}

wide_fn! {
    /// Backward of the receiving nodes `lo..hi` (the equations of
    /// [`crate::autodiff::ops::edge_attention`]). Returns the chunk's partial sums of `dwe`
    /// (`[De, D]`) and `da` (`[D]`), each empty unless wanted.
    fn backward_chunk<T: Real>(
        x: &Inputs<'_, T>,
        csr: &Csr,
        up: Upstream<'_, T>,
        want: Wants,
        lo: usize,
        hi: usize,
        out: ChunkOut<'_, T>,
    ) -> (Vec<T>, Vec<T>) {
        let Upstream { y, g, alpha } = up;
        let Dims { d, de, heads, dh, .. } = x.dims;
        let slope = x.slope;
        let base = csr.offsets[lo];
        let mut dwe = vec![T::zero(); if want.we { de * d } else { 0 }];
        let mut da = vec![T::zero(); if want.a { d } else { 0 }];
        let (mut z, mut dz) = (vec![T::zero(); d], vec![T::zero(); d]);
        let (mut gy, mut ds) = (vec![T::zero(); heads], vec![T::zero(); heads]);
        for i in lo..hi {
            let (gi, yi) = (&g[i * d..][..d], &y[i * d..][..d]);
            for h in 0..heads {
                gy[h] = dot(&gi[h * dh..][..dh], &yi[h * dh..][..dh]);
            }
            for p in csr.offsets[i]..csr.offsets[i + 1] {
                let k = csr.order[p];
                // Recomputed with the forward's code, so with its bits.
                x.edge_z(&mut z, i, k);
                let al = &alpha[p * heads..][..heads];
                for h in 0..heads {
                    ds[h] = al[h] * (dot(&gi[h * dh..][..dh], &z[h * dh..][..dh]) - gy[h]);
                }
                for h in 0..heads {
                    let (alh, dsh) = (al[h], ds[h]);
                    let (gh, zh, ah) = (&gi[h * dh..][..dh], &z[h * dh..][..dh], &x.a[h * dh..][..dh]);
                    let dzh = &mut dz[h * dh..][..dh];
                    for c in 0..dh {
                        let d_act = if zh[c] > T::zero() { T::one() } else { slope };
                        dzh[c] = alh * gh[c] + dsh * ah[c] * d_act;
                    }
                    if want.a {
                        let dah = &mut da[h * dh..][..dh];
                        for c in 0..dh {
                            dah[c] += dsh * lrelu(zh[c], slope);
                        }
                    }
                }
                if want.zi {
                    let row = &mut out.dzi[(i - lo) * d..][..d];
                    row.iter_mut().zip(&dz).for_each(|(o, &v)| *o += v);
                }
                let q = p - base;
                if want.zj {
                    out.dz[q * d..][..d].copy_from_slice(&dz);
                }
                if want.e {
                    for r in 0..de {
                        out.de[q * de + r] = dot(&dz, &x.we[r * d..][..d]);
                    }
                }
                if want.we {
                    for (r, &ev) in x.e[k * de..][..de].iter().enumerate() {
                        dwe[r * d..][..d].iter_mut().zip(&dz).for_each(|(o, &v)| *o += ev * v);
                    }
                }
            }
        }
        (dwe, da)
    }
}

/// Adds the chunks' partial sums, in chunk order, to `slot` (so the bits do not depend on which
/// thread ran which chunk).
pub(crate) fn add_partials<T: Real>(slot: &mut [T], partials: impl Iterator<Item = Vec<T>>, total: &mut [T]) {
    for part in partials {
        total.iter_mut().zip(&part).for_each(|(t, &v)| *t += v);
    }
    slot.iter_mut().zip(total.iter()).for_each(|(o, &v)| *o += v);
}

/// Forward over every receiving node: the output rows `agg` (`[N, D]`, zero on entry) and the
/// attention weights `alpha_csr` (`[E, H]`, in `by_dst`'s CSR order), chunks in parallel.
pub(crate) fn forward<T: Real>(x: &Inputs<'_, T>, by_dst: &Csr, agg: &mut [T], alpha_csr: &mut [T]) {
    let Dims { n, d, heads, .. } = x.dims;
    let chunks = n.div_ceil(NODE_CHUNK);
    let lens = (0..chunks).map(|c| {
        let (lo, hi) = chunk_nodes(c, n);
        (by_dst.offsets[hi] - by_dst.offsets[lo]) * heads
    });
    let alpha_parts = split_by(alpha_csr, lens);
    agg.par_chunks_mut(NODE_CHUNK * d)
        .with_min_len(min_chunks_per_task(by_dst.order.len(), chunks))
        .zip(alpha_parts)
        .enumerate()
        .for_each(|(c, (rows, alpha))| {
            let (lo, hi) = chunk_nodes(c, n);
            forward_chunk(x, by_dst, lo, hi, rows, alpha);
        });
}

/// Where [`backward`] writes its per-row results; each is empty when not wanted.
pub(crate) struct Rows<'s, T> {
    /// `dzi` (`[N, D]`, accumulated into: it is the gradient slot).
    pub dzi: &'s mut [T],
    /// `dz` of every edge in CSR order (`[E, D]`), for [`sum_by_sender`].
    pub dz: &'s mut [T],
    /// `de` of every edge in CSR order (`[E, De]`), for [`to_edge_order`].
    pub de: &'s mut [T],
}

/// Backward over every receiving node, chunks in parallel, from the output, its gradient and
/// the saved CSR-ordered weights (`up`): fills `rows` and returns each chunk's partial sums of
/// `dwe` and `da`, in chunk order, for [`add_partials`].
pub(crate) fn backward<T: Real>(
    x: &Inputs<'_, T>,
    by_dst: &Csr,
    up: Upstream<'_, T>,
    want: Wants,
    rows: Rows<'_, T>,
) -> (Vec<Vec<T>>, Vec<Vec<T>>) {
    let Dims { n, d, de, .. } = x.dims;
    let chunks = n.div_ceil(NODE_CHUNK);
    let nodes_of = |c: usize| {
        let (lo, hi) = chunk_nodes(c, n);
        hi - lo
    };
    let edges_of = |c: usize| {
        let (lo, hi) = chunk_nodes(c, n);
        by_dst.offsets[hi] - by_dst.offsets[lo]
    };
    let width = |w: bool, k: usize| if w { k } else { 0 };
    let dzi = split_by(rows.dzi, (0..chunks).map(|c| width(want.zi, nodes_of(c) * d)));
    let dz = split_by(rows.dz, (0..chunks).map(|c| width(want.zj, edges_of(c) * d)));
    let dee = split_by(rows.de, (0..chunks).map(|c| width(want.e, edges_of(c) * de)));
    let tasks: Vec<_> = dzi.into_iter().zip(dz).zip(dee).enumerate().collect();
    tasks
        .into_par_iter()
        .with_min_len(min_chunks_per_task(by_dst.order.len(), chunks))
        .map(|(c, ((dzi, dz), de))| {
            let (lo, hi) = chunk_nodes(c, n);
            backward_chunk(x, by_dst, up, want, lo, hi, ChunkOut { dzi, dz, de })
        })
        .unzip()
}

/// `dzj[j] += sum of dz over the edges leaving j`: the CSR positions grouped by sender (stably, so
/// each row sums its edges in one fixed order), rows in parallel chunks.
pub(crate) fn sum_by_sender<T: Real>(x: &Inputs<'_, T>, by_dst: &Csr, dz: &[T], dzj: &mut [T]) {
    let Dims { n, d, .. } = x.dims;
    let by_src = Csr::group(by_dst.order.iter().map(|&k| x.src[k]), n);
    let min_len = min_chunks_per_task(by_dst.order.len(), n.div_ceil(NODE_CHUNK));
    dzj.par_chunks_mut(NODE_CHUNK * d).with_min_len(min_len).enumerate().for_each(|(c, rows)| {
        let (lo, hi) = chunk_nodes(c, n);
        sender_rows(&by_src, dz, d, lo, hi, rows)
    });
}

wide_fn! {
    /// Rows `lo..hi` of `dzj` (`rows`, from row `lo`): each adds `dz` of the edges its node sends,
    /// in `by_src`'s order.
    fn sender_rows<T: Real>(by_src: &Csr, dz: &[T], d: usize, lo: usize, hi: usize, rows: &mut [T]) {
        for j in lo..hi {
            let row = &mut rows[(j - lo) * d..(j - lo + 1) * d];
            for &p in &by_src.order[by_src.span(j, j + 1)] {
                row.iter_mut().zip(&dz[p * d..(p + 1) * d]).for_each(|(o, &v)| *o += v);
            }
        }
    }
}

/// Adds rows of `width` values kept in CSR order (`csr_rows`) to `out` in edge order: one row per
/// edge, no sums across edges. Forward's `alpha` and backward's `de` go back to edge order so.
pub(crate) fn to_edge_order<T: Real>(by_dst: &Csr, csr_rows: &[T], width: usize, out: &mut [T]) {
    for (p, &k) in by_dst.order.iter().enumerate() {
        out[k * width..(k + 1) * width]
            .iter_mut()
            .zip(&csr_rows[p * width..(p + 1) * width])
            .for_each(|(o, &v)| *o += v);
    }
}
