//! Fused GATv2-style edge attention: per-edge projection, LeakyReLU scores, a softmax over each
//! node's incoming edges and the attention-weighted sum, in one op (the core of a DEGAT layer,
//! eq. 23).
//!
//! Inputs: `zi, zj [N, D]` (a node's projections as a receiver and as a sender), edge features
//! `e [E, De]`, the edge projection `we [De, D]`, attention vectors `a [H, dh]` with `H dh = D`,
//! and edges `src_k -> dst_k`. Head `h` owns columns `h dh .. (h + 1) dh`; `c` below is a column,
//! `h(c)` its head. For edge `k` into node `i = dst_k`:
//!
//! ```text
//! z_k        = zi[i] + zj[src_k] + e_k we                                  [D]
//! s_k,h      = sum_{c in h} a[c] LReLU(z_k[c])                  (LReLU(x) = x if x > 0 else slope x)
//! alpha_k,h  = exp(s_k,h - m_i,h) / sum_{k' -> i} exp(s_k',h - m_i,h)   (m_i,h: max over k' -> i)
//! y_i[c]     = sum_{k -> i} alpha_k,h(c) z_k[c]                 (0 for a node without incoming edges)
//! ```
//!
//! Backward, with `G = dL/dy` and `y` the op's output (`G_i,h . y_i,h` is the dot product over
//! head `h`'s columns; softmax's Jacobian reduces to that one number per node and head):
//!
//! ```text
//! ds_k,h   = alpha_k,h (G_i,h . z_k,h - G_i,h . y_i,h)
//! dz_k[c]  = alpha_k,h(c) G_i[c] + ds_k,h(c) a[c] LReLU'(z_k[c])
//! dzi[i]  += sum_{k -> i} dz_k        dzj[src_k] += dz_k        de_k = dz_k we^T
//! dwe     += sum_k e_k^T dz_k         da[c] += sum_k ds_k,h(c) LReLU(z_k[c])
//! ```
//!
//! The op returns `alpha [E, H]` as a second output, a *constant*: no gradient flows through it
//! (the layers return it for inspection; training losses never read it).
//!
//! Layout and cost: the fused op never materialises an `[E, D]` tensor in forward and
//! recomputes `z_k` in backward; its loops, their chunking across threads and why every bit is
//! the same for any thread count are in [`crate::autodiff::kernels::edge_attention`], below the
//! op. This file checks the operands, keeps what backward needs and calls those kernels.
//!
//! [`Tape::edge_attention_reference`] computes the same from plain tensor ops (gathers, a
//! product, LeakyReLU, segment softmax, a scatter-add), one line per formula above: read it
//! first. The fused op below is the fast path the DEGAT layers call.
//!
//! With attention vectors `a = 0` every score is 0, so node 1's two incoming edges get weight 1/2
//! each and its output is the mean of their `z`; node 0, with only its self-loop, gets that edge's
//! `z` with weight 1:
//!
//! ```
//! use mmdegat::autodiff::ops::edge_attention::EdgeGraph;
//! use mmdegat::autodiff::{Indices, Tape, Tensor};
//! let mut t = Tape::<f64>::new();
//! let m = |t: &mut Tape<f64>, shape: Vec<usize>, v: Vec<f64>| t.param(Tensor::from_shape_vec(shape, v).unwrap());
//! let zi = m(&mut t, vec![2, 2], vec![0.0, 0.0, 10.0, 20.0]);
//! let zj = m(&mut t, vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]);
//! let e = m(&mut t, vec![3, 1], vec![1.0, 2.0, 3.0]);
//! let we = m(&mut t, vec![1, 2], vec![1.0, -1.0]); // e_k we = [e_k, -e_k]
//! let a = m(&mut t, vec![1, 2], vec![0.0, 0.0]); // 1 head of width 2
//! let (src, dst): (Indices, Indices) = (vec![0, 1, 0].into(), vec![1, 1, 0].into());
//! let (y, alpha) = t.edge_attention([zi, zj, e, we, a], EdgeGraph::new(&src, &dst, 2), 0.2).unwrap();
//! // z_0 = zi[1] + zj[0] + [1, -1] = [12, 21], z_1 = [15, 22], z_2 = zi[0] + zj[0] + [3, -3] = [4, -1].
//! let want = [4.0, -1.0, 13.5, 21.5];
//! assert!(t.value(y).iter().zip(want).all(|(&v, w)| (v - w).abs() < 1e-12));
//! let want = [0.5, 0.5, 1.0];
//! assert!(t.value(alpha).iter().zip(want).all(|(&v, w)| (v - w).abs() < 1e-12));
//! ```

use crate::autodiff::error::{AutodiffError, Result};
use crate::autodiff::kernels::edge_attention::{self as kernel, Csr, Dims, Inputs, Rows, Upstream, Wants};
use crate::autodiff::ops::index::check_indices;
use crate::autodiff::pool::BufferPool;
use crate::autodiff::scalar::Real;
use crate::autodiff::tape::{Backward, Flat, GradSlots, Indices, Tape, Tensor, Var};

/// What backward needs, saved on the op by a recording tape.
struct Saved<T> {
    src: Indices,
    by_dst: Csr,
    /// Attention weights `[E, H]` in CSR order (row `p` is edge `by_dst.order[p]`).
    alpha: Vec<T>,
    heads: usize,
    slope: T,
}

/// A recorded edge attention: the five inputs `[zi, zj, e, we, a]` and what backward needs.
pub(crate) struct EdgeAttention<T> {
    inputs: [Var; 5],
    saved: Saved<T>,
}

impl<T: Real> Backward<T> for EdgeAttention<T> {
    fn name(&self) -> &'static str {
        "edge_attention"
    }

    fn inputs(&self) -> Vec<Var> {
        self.inputs.to_vec()
    }

    fn recycle(self: Box<Self>, pool: &mut BufferPool<T>) {
        pool.recycle_vec(self.saved.alpha);
    }

    /// Accumulates the gradients of `inputs = [zi, zj, e, we, a]` (those that want one) from the
    /// output gradient `g` and the output `y` (the equations of the module docs).
    fn backward(&self, acc: &mut GradSlots<'_, T>, y: &Tensor<T>, g: &Tensor<T>) {
        let ([zi, zj, e, we, a], s) = (self.inputs, &self.saved);
        let want = Wants { zi: acc.wants(zi), zj: acc.wants(zj), e: acc.wants(e), we: acc.wants(we), a: acc.wants(a) };
        let (n, d) = (acc.value(zi).shape()[0], acc.value(zi).shape()[1]);
        let de = acc.value(e).shape()[1];
        let flat = |v: Var| acc.value(v).flat();
        let x = Inputs {
            zi: flat(zi),
            zj: flat(zj),
            e: flat(e),
            we: flat(we),
            a: flat(a),
            src: &s.src,
            dims: Dims { n, d, de, heads: s.heads, dh: d / s.heads },
            slope: s.slope,
        };
        let num_edges = s.by_dst.order.len();
        // Backward writes every row of both (one per edge), so neither is zero-filled first.
        let mut dz_buf = acc.overwritten_buffer(if want.zj { num_edges * d } else { 0 });
        let mut de_buf = acc.overwritten_buffer(if want.e { num_edges * de } else { 0 });
        let (dwe_parts, da_parts) = {
            let dzi: &mut [T] = if want.zi { acc.slot(zi).flat_mut() } else { &mut [] };
            let rows = Rows { dzi, dz: &mut dz_buf, de: &mut de_buf };
            let up = Upstream { y: y.flat(), g: g.flat(), alpha: &s.alpha };
            kernel::backward(&x, &s.by_dst, up, want, rows)
        };
        if want.zj {
            kernel::sum_by_sender(&x, &s.by_dst, &dz_buf, acc.slot(zj).flat_mut());
        }
        if want.e {
            kernel::to_edge_order(&s.by_dst, &de_buf, de, acc.slot(e).flat_mut());
        }
        acc.recycle_vec(dz_buf);
        acc.recycle_vec(de_buf);
        if want.we {
            let mut total = acc.buffer(de * d);
            kernel::add_partials(acc.slot(we).flat_mut(), dwe_parts.into_iter(), &mut total);
            acc.recycle_vec(total);
        }
        if want.a {
            let mut total = acc.buffer(d);
            kernel::add_partials(acc.slot(a).flat_mut(), da_parts.into_iter(), &mut total);
            acc.recycle_vec(total);
        }
    }
}

/// The graph an edge attention runs over: edge `k` carries a message from node `src[k]` to node
/// `dst[k]`, among `num_nodes` nodes.
#[derive(Debug, Clone, Copy)]
pub struct EdgeGraph<'a> {
    /// Sending node of each edge.
    pub src: &'a Indices,
    /// Receiving node of each edge.
    pub dst: &'a Indices,
    /// Nodes (rows of `zi` and `zj`).
    pub num_nodes: usize,
}

impl<'a> EdgeGraph<'a> {
    /// The edges `src[k] -> dst[k]` among `num_nodes` nodes.
    pub fn new(src: &'a Indices, dst: &'a Indices, num_nodes: usize) -> Self {
        EdgeGraph { src, dst, num_nodes }
    }
}

impl<T: Real> Tape<T> {
    /// Checks the operands `[zi, zj, e, we, a]` of [`Tape::edge_attention`] and returns their
    /// sizes.
    fn edge_attention_dims(
        &self,
        [zi, zj, e, we, a]: [Var; 5],
        src: &[usize],
        dst: &[usize],
        num_nodes: usize,
    ) -> Result<Dims> {
        let op = "edge_attention";
        let shape = |v: Var| self.shape(v).to_vec();
        let bad = |lhs: Vec<usize>, rhs: Vec<usize>, reason: &str| AutodiffError::Shape {
            op,
            lhs,
            rhs,
            reason: reason.into(),
        };
        let (szi, se, swe, sa) = (shape(zi), shape(e), shape(we), shape(a));
        if szi.len() != 2 || szi[0] != num_nodes {
            return Err(bad(szi, vec![num_nodes], "zi must be [num_nodes, D]"));
        }
        if shape(zj) != szi {
            return Err(bad(szi, shape(zj), "zi and zj must have the same shape [N, D]"));
        }
        if src.len() != dst.len() {
            return Err(bad(vec![src.len()], vec![dst.len()], "src and dst must have one entry per edge"));
        }
        if se.len() != 2 || se[0] != src.len() {
            return Err(bad(se, vec![src.len()], "e must be [E, De] with one row per edge"));
        }
        let d = szi[1];
        if swe != [se[1], d] {
            return Err(bad(swe, vec![se[1], d], "we must be [De, D]"));
        }
        if sa.len() != 2 || sa[0] == 0 || sa[1] == 0 || sa[0] * sa[1] != d {
            return Err(bad(sa, vec![d], "a must be [H, dh] with H, dh >= 1 and H dh = D"));
        }
        check_indices(op, src, num_nodes)?;
        check_indices(op, dst, num_nodes)?;
        Ok(Dims { n: num_nodes, d, de: se[1], heads: sa[0], dh: sa[1] })
    }

    /// Fused GATv2-style edge attention (the equations are in the module docs): for each edge
    /// `src_k -> dst_k`, `z_k = zi[dst_k] + zj[src_k] + e_k we`; per head, LeakyReLU(`slope`)
    /// scores against `a`, a softmax over each node's incoming edges, and the weighted sum of
    /// `z`. Shapes: `zi, zj [N, D]` with `N = num_nodes`, `e [E, De]`, `we [De, D]`,
    /// `a [H, dh]` with `H dh = D`; `src` and `dst` have `E` entries `< N`.
    ///
    /// Returns `(agg [N, D], alpha [E, H])`. `agg` is differentiable with respect to all five
    /// inputs (a node without incoming edges gets a zero row). `alpha` is recorded as a
    /// constant: no gradient flows back through it.
    pub fn edge_attention(
        &mut self,
        [zi, zj, e, we, a]: [Var; 5],
        graph: EdgeGraph<'_>,
        slope: T,
    ) -> Result<(Var, Var)> {
        let EdgeGraph { src, dst, num_nodes } = graph;
        let dims = self.edge_attention_dims([zi, zj, e, we, a], src, dst, num_nodes)?;
        let Dims { n, d, heads, .. } = dims;
        let num_edges = src.len();
        let by_dst = Csr::group(dst.iter().copied(), n);
        let mut agg = self.zeros(&[n, d]);
        let mut alpha_csr = self.pool.zeros(num_edges * heads);
        {
            let flat = |v: Var| self.value(v).flat();
            let x = Inputs { zi: flat(zi), zj: flat(zj), e: flat(e), we: flat(we), a: flat(a), src, dims, slope };
            kernel::forward(&x, &by_dst, agg.flat_mut(), &mut alpha_csr);
        }
        let mut alpha = self.zeros(&[num_edges, heads]);
        kernel::to_edge_order(&by_dst, &alpha_csr, heads, alpha.flat_mut());
        let inputs = [zi, zj, e, we, a];
        // Keep the CSR-ordered weights only where backward will read them (a recording tape and
        // an input that wants a gradient); `push` drops the op otherwise.
        let needs_grad = self.is_recording() && inputs.iter().any(|&v| self.requires_grad(v));
        let alpha_saved = if needs_grad {
            alpha_csr
        } else {
            self.pool.recycle_vec(alpha_csr);
            Vec::new()
        };
        let saved = Saved { src: src.clone(), by_dst, alpha: alpha_saved, heads, slope };
        let out = self.push(agg, &inputs, EdgeAttention { inputs, saved });
        let alpha = self.constant(alpha);
        Ok((out, alpha))
    }

    /// The same computation as [`Tape::edge_attention`], written as the plain tensor ops of the
    /// module docs' formulas, with the same arguments and results: the version to read.
    /// Each line is one op, and backward is theirs: `z` gathered and summed, LeakyReLU, the
    /// per-head scores as a product with a block matrix built from `a`, [`Tape::segment_softmax`]
    /// over each node's incoming edges, the weights spread back over their head's columns, and
    /// a [`Tape::scatter_add`] into the receiving nodes. It materialises every `[E, D]`
    /// intermediate that the fused op avoids; the tests check the two against each other, values
    /// and all five gradients, to 1e-12. Unlike the fused op, its `alpha` is differentiable.
    ///
    /// ```
    /// use mmdegat::autodiff::ops::edge_attention::EdgeGraph;
    /// use mmdegat::autodiff::{Indices, Tape, Tensor};
    /// let mut t = Tape::<f64>::new();
    /// let m = |t: &mut Tape<f64>, shape: Vec<usize>, v: Vec<f64>| t.param(Tensor::from_shape_vec(shape, v).unwrap());
    /// let zi = m(&mut t, vec![2, 2], vec![0.0, 0.0, 10.0, 20.0]);
    /// let zj = m(&mut t, vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]);
    /// let e = m(&mut t, vec![3, 1], vec![1.0, 2.0, 3.0]);
    /// let we = m(&mut t, vec![1, 2], vec![1.0, -1.0]);
    /// let a = m(&mut t, vec![1, 2], vec![0.3, -0.1]);
    /// let (src, dst): (Indices, Indices) = (vec![0, 1, 0].into(), vec![1, 1, 0].into());
    /// let (fast, _) = t.edge_attention([zi, zj, e, we, a], EdgeGraph::new(&src, &dst, 2), 0.2).unwrap();
    /// let (plain, _) = t.edge_attention_reference([zi, zj, e, we, a], EdgeGraph::new(&src, &dst, 2), 0.2).unwrap();
    /// assert!(t.value(fast).iter().zip(t.value(plain)).all(|(x, y)| (x - y).abs() < 1e-12));
    /// ```
    pub fn edge_attention_reference(
        &mut self,
        [zi, zj, e, we, a]: [Var; 5],
        graph: EdgeGraph<'_>,
        slope: T,
    ) -> Result<(Var, Var)> {
        let EdgeGraph { src, dst, num_nodes } = graph;
        let dims = self.edge_attention_dims([zi, zj, e, we, a], src, dst, num_nodes)?;
        let Dims { d, heads, dh, .. } = dims;
        // z_k = zi[dst_k] + zj[src_k] + e_k we
        let z_dst = self.index_select(zi, dst)?;
        let z_src = self.index_select(zj, src)?;
        let z_edge = self.matmul(e, we)?;
        let z = self.add(z_dst, z_src)?;
        let z = self.add(z, z_edge)?;
        // s_k,h = sum_{c in h} a[c] LReLU(z_k[c]): LReLU(z) [E, D] times a block matrix [D, H]
        // whose column h holds head h's part of `a` and zeros elsewhere.
        let in_head = |c: usize, h: usize| if c / dh == h { T::one() } else { T::zero() };
        let mask: Vec<T> = (0..d * heads).map(|i| in_head(i / heads, i % heads)).collect();
        let mask = self.constant_from(&[d, heads], &mask)?;
        let a_col = self.reshape(a, &[d, 1])?;
        let a_blocks = self.mul(a_col, mask)?;
        let act = self.leaky_relu(z, slope);
        let score = self.matmul(act, a_blocks)?;
        // alpha_k,h: softmax over the edges into each node.
        let alpha = self.segment_softmax(score, dst, num_nodes)?;
        // y_i[c] = sum_{k -> i} alpha_k,h(c) z_k[c]: alpha [E, H] spread to [E, D] by the
        // transposed block pattern, times z, summed into the receiving nodes.
        let spread: Vec<T> = (0..heads * d).map(|i| in_head(i % d, i / d)).collect();
        let spread = self.constant_from(&[heads, d], &spread)?;
        let weights = self.matmul(alpha, spread)?;
        let messages = self.mul(z, weights)?;
        Ok((self.scatter_add(messages, dst, num_nodes)?, alpha))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use std::sync::Arc;

    /// A random graph of `n` nodes and `edges` edges where the last `empty` nodes receive
    /// nothing (they still send), and the five inputs for it.
    struct Case {
        src: Indices,
        dst: Indices,
        n: usize,
        inputs: Vec<Tensor<f64>>,
    }

    fn case(seed: u64, n: usize, edges: usize, empty: usize, heads: usize, dh: usize, de: usize) -> Case {
        let mut g = Gen::new(seed);
        let (src, dst) = (g.indices(edges, n), g.indices(edges, n - empty));
        let d = heads * dh;
        let inputs = vec![
            g.uniform(&[n, d], -1.0, 1.0),
            g.uniform(&[n, d], -1.0, 1.0),
            g.uniform(&[edges, de], -1.0, 1.0),
            g.uniform(&[de, d], -0.5, 0.5),
            g.uniform(&[heads, dh], -1.5, 1.5),
        ];
        Case { src, dst, n, inputs }
    }

    fn composed<T: Real>(t: &mut Tape<T>, v: &[Var], src: &Indices, dst: &Indices, n: usize) -> Result<(Var, Var)> {
        t.edge_attention_reference([v[0], v[1], v[2], v[3], v[4]], EdgeGraph::new(src, dst, n), T::c(0.2))
    }

    fn fused<T: Real>(t: &mut Tape<T>, v: &[Var], src: &Indices, dst: &Indices, n: usize) -> Result<(Var, Var)> {
        t.edge_attention([v[0], v[1], v[2], v[3], v[4]], EdgeGraph::new(src, dst, n), T::c(0.2))
    }

    type Run<T> = (Tensor<T>, Tensor<T>, Vec<Option<Tensor<T>>>);
    type Recipe<T> = fn(&mut Tape<T>, &[Var], &Indices, &Indices, usize) -> Result<(Var, Var)>;

    /// Values of (agg, alpha) and the gradients of `sum(agg * seed)` for the inputs marked in
    /// `params` (the others are constants).
    fn run<T: Real>(c: &Case, f: Recipe<T>, params: [bool; 5], seed: &Tensor<T>) -> Run<T> {
        let mut t = Tape::<T>::new();
        let vars: Vec<Var> = c
            .inputs
            .iter()
            .zip(params)
            .map(|(x, p)| {
                let x = x.mapv(T::c);
                if p {
                    t.param(x)
                } else {
                    t.constant(x)
                }
            })
            .collect();
        let (agg, alpha) = f(&mut t, &vars, &c.src, &c.dst, c.n).unwrap();
        t.backward_with(agg, seed.clone()).unwrap();
        let grads = vars.iter().map(|&v| t.grad(v).cloned()).collect();
        (t.value(agg).clone(), t.value(alpha).clone(), grads)
    }

    fn max_diff(a: &Tensor<f64>, b: &Tensor<f64>) -> f64 {
        assert_eq!(a.shape(), b.shape());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn matches_the_composed_ops_in_values_and_every_gradient() {
        // 150 nodes: three chunks, and the last 12 nodes have no incoming edge. 4 heads of 16
        // is the layers' layout, whose forward runs on compile-time sizes.
        for (seed, heads, dh, de) in [(1, 4, 4, 3), (2, 2, 9, 1), (3, 1, 5, 4), (6, 4, 16, 3)] {
            let c = case(seed, 150, 480, 12, heads, dh, de);
            let g = Gen::new(seed + 10).uniform(&[150, heads * dh], -1.0, 1.0);
            let (va, aa, ga) = run(&c, fused::<f64>, [true; 5], &g);
            let (vb, ab, gb) = run(&c, composed::<f64>, [true; 5], &g);
            assert!(max_diff(&va, &vb) < 1e-12, "agg: {}", max_diff(&va, &vb));
            assert!(max_diff(&aa, &ab) < 1e-12, "alpha: {}", max_diff(&aa, &ab));
            for (i, (x, y)) in ga.iter().zip(&gb).enumerate() {
                let (x, y) = (x.as_ref().unwrap(), y.as_ref().unwrap());
                assert!(max_diff(x, y) < 1e-12, "input {i}: {}", max_diff(x, y));
                assert!(x.iter().any(|v| v.abs() > 1e-3), "input {i}: a non-trivial gradient");
            }
            // Nodes without incoming edges: zero output, no gradient through their zi row.
            let gzi = ga[0].as_ref().unwrap();
            for i in 138..150 {
                let zero = |t: &Tensor<f64>| t.index_axis(ndarray::Axis(0), i).iter().all(|&v| v == 0.0);
                assert!(zero(&va) && zero(gzi), "node {i}");
            }
        }
    }

    #[test]
    fn only_wanted_gradients_are_computed_and_each_has_the_same_bits() {
        let c = case(4, 90, 300, 5, 2, 4, 3);
        let g = Gen::new(5).uniform(&[90, 8], -1.0, 1.0);
        let (_, _, all) = run(&c, fused::<f64>, [true; 5], &g);
        for i in 0..5 {
            let mut params = [false; 5];
            params[i] = true;
            let (_, _, one) = run(&c, fused::<f64>, params, &g);
            for (j, gj) in one.iter().enumerate() {
                if j == i {
                    assert_eq!(gj, &all[i], "input {i}");
                } else {
                    assert!(gj.is_none(), "input {j} is a constant");
                }
            }
        }
    }

    #[test]
    fn gradients_accumulate_into_an_input_used_twice() {
        // zi = zj: the two contributions land in one slot, as the composed ops' do.
        let c = case(6, 40, 120, 3, 2, 3, 2);
        let same: Recipe<f64> =
            |t, v, src, dst, n| t.edge_attention([v[0], v[0], v[2], v[3], v[4]], EdgeGraph::new(src, dst, n), 0.2);
        let same_composed: Recipe<f64> = |t, v, src, dst, n| {
            let w = [v[0], v[0], v[2], v[3], v[4]];
            composed(t, &w, src, dst, n)
        };
        let g = Gen::new(7).uniform(&[40, 6], -1.0, 1.0);
        let (va, _, ga) = run(&c, same, [true; 5], &g);
        let (vb, _, gb) = run(&c, same_composed, [true; 5], &g);
        assert!(max_diff(&va, &vb) < 1e-12);
        let (x, y) = (ga[0].as_ref().unwrap(), gb[0].as_ref().unwrap());
        assert!(max_diff(x, y) < 1e-12, "{}", max_diff(x, y));
    }

    /// The same bits for 1, 2 and 3 threads: the chunks and the order of every sum are fixed.
    #[test]
    fn results_are_bit_identical_for_any_thread_count() {
        // 2,000 nodes (32 chunks) and 6,000 edges at the model's width: the parallel paths run.
        let c = case(8, 2000, 6000, 20, 4, 16, 3);
        let seed = Gen::new(9).uniform(&[2000, 64], -1.0, 1.0).mapv(|v| v as f32);
        let bits = |r: &Run<f32>| -> Vec<u32> {
            let grads = r.2.iter().flat_map(|g| g.as_ref().unwrap().iter().copied());
            r.0.iter().chain(r.1.iter()).copied().chain(grads).map(f32::to_bits).collect()
        };
        let at = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| bits(&run(&c, fused::<f32>, [true; 5], &seed)))
        };
        let one = at(1);
        for threads in [2, 3] {
            assert!(one == at(threads), "{threads} threads differ from 1");
        }
    }

    #[test]
    fn attention_sums_to_one_per_node_and_head_and_inference_keeps_no_op() {
        let c = case(10, 30, 90, 4, 3, 2, 2);
        let mut t = Tape::<f64>::inference();
        let v: Vec<Var> = c.inputs.iter().map(|x| t.param(x.clone())).collect();
        let (agg, alpha) = fused(&mut t, &v, &c.src, &c.dst, c.n).unwrap();
        assert!(!t.requires_grad(agg) && !t.requires_grad(alpha));
        let alpha = t.value(alpha);
        assert_eq!(alpha.shape(), &[90, 3]);
        for i in 0..26 {
            for h in 0..3 {
                let s: f64 = (0..90).filter(|&k| c.dst[k] == i).map(|k| alpha[[k, h]]).sum();
                let has = c.dst.contains(&i);
                assert!(if has { (s - 1.0).abs() < 1e-12 } else { s == 0.0 }, "node {i} head {h}: {s}");
            }
        }
        // Recording, alpha is a constant even though every input wants a gradient.
        let mut t = Tape::<f64>::new();
        let v: Vec<Var> = c.inputs.iter().map(|x| t.param(x.clone())).collect();
        let (agg, alpha) = fused(&mut t, &v, &c.src, &c.dst, c.n).unwrap();
        assert!(t.requires_grad(agg) && !t.requires_grad(alpha));
    }

    #[test]
    fn a_graph_without_edges_gives_zeros_and_zero_gradients() {
        let c =
            Case { src: Arc::from(vec![]), dst: Arc::from(vec![]), n: 3, inputs: case(11, 3, 0, 0, 2, 2, 1).inputs };
        let (agg, alpha, grads) = run(&c, fused::<f64>, [true; 5], &Tensor::ones(vec![3, 4]));
        assert!(agg.iter().all(|&v| v == 0.0) && alpha.shape() == [0, 2]);
        for g in grads.iter().flatten() {
            assert!(g.iter().all(|&v| v == 0.0));
        }
    }

    #[test]
    fn bad_shapes_and_indices_are_typed_errors() {
        let mut t = Tape::<f64>::new();
        let z = t.constant(Tensor::zeros(vec![4, 6]));
        let z5 = t.constant(Tensor::zeros(vec![5, 6]));
        let e = t.constant(Tensor::zeros(vec![3, 2]));
        let we = t.constant(Tensor::zeros(vec![2, 6]));
        let we_bad = t.constant(Tensor::zeros(vec![3, 6]));
        let a = t.constant(Tensor::zeros(vec![3, 2]));
        let a_bad = t.constant(Tensor::zeros(vec![4, 2]));
        let idx = |v: Vec<usize>| -> Indices { Arc::from(v) };
        let (src, dst) = (idx(vec![0, 1, 2]), idx(vec![1, 1, 3]));
        assert!(t.edge_attention([z, z, e, we, a], EdgeGraph::new(&src, &dst, 4), 0.2).is_ok());
        let shape_err = |r: Result<(Var, Var)>| matches!(r, Err(AutodiffError::Shape { op: "edge_attention", .. }));
        assert!(
            shape_err(t.edge_attention([z, z, e, we, a], EdgeGraph::new(&src, &dst, 5), 0.2)),
            "num_nodes != rows of zi"
        );
        assert!(shape_err(t.edge_attention([z, z5, e, we, a], EdgeGraph::new(&src, &dst, 4), 0.2)), "zj shape");
        assert!(shape_err(t.edge_attention([z, z, e, we_bad, a], EdgeGraph::new(&src, &dst, 4), 0.2)), "we rows");
        assert!(shape_err(t.edge_attention([z, z, e, we, a_bad], EdgeGraph::new(&src, &dst, 4), 0.2)), "H dh != D");
        assert!(
            shape_err(t.edge_attention([z, z, e, we, a], EdgeGraph::new(&idx(vec![0, 1]), &idx(vec![0, 1]), 4), 0.2)),
            "E"
        );
        assert!(
            shape_err(t.edge_attention([z, z, e, we, a], EdgeGraph::new(&src, &idx(vec![0, 1]), 4), 0.2)),
            "dst length"
        );
        let err = t.edge_attention([z, z, e, we, a], EdgeGraph::new(&src, &idx(vec![1, 4, 0]), 4), 0.2).unwrap_err();
        assert_eq!(err, AutodiffError::Index { op: "edge_attention", index: 4, position: 1, bound: 4 });
        assert!(
            t.edge_attention([z, z, e, we, a], EdgeGraph::new(&idx(vec![0, 9, 0]), &dst, 4), 0.2).is_err(),
            "src bound"
        );
    }
}
