//! The dynamic edge-aware graph attention layer (DEGAT, eq. 23): GATv2-style attention whose
//! scores see the edge features.
//!
//! For an edge `j -> i` (`j = src`, `i = dst`, the receiving node) with feature `e_ij`:
//!
//! ```text
//! z_ij     = W [h_i || h_j || e_ij] + b                  [heads * dh]
//! score_ij = sum_d a[head, d] LeakyReLU_0.2(z_ij)[head, d]   per head
//! alpha_ij = softmax of score over the incoming edges of i  (max-subtracted, per head)
//! h_i'     = ELU( sum_j alpha_ij z_ij )                   (heads concatenated)
//! ```
//!
//! `W` is one `[2 d_in + d_edge, heads dh]` parameter, exactly the map of the concatenation.
//! It is applied block by block, `z_ij = (h W_i + b)[i] + (h W_j)[j] + e_ij W_e` (the same sum):
//! each node's features are multiplied once per layer instead of once per edge (a batch has
//! about three times as many edges as nodes). The two node products are ordinary tape ops;
//! everything per edge (forming `z`, the scores, the softmax over a node's incoming edges and
//! the weighted sum) is one fused op, [`Tape::edge_attention`](crate::autodiff::Tape::edge_attention),
//! which never materialises an `[E, heads dh]` tensor. Edge counts per graph are free: softmax
//! and sum run over whatever edges point at a node, and a node with only its self-loop attends
//! to itself.
//!
//! Initialisation: `W` orthogonal with gain sqrt 2 (the layer is followed by ELU), `b` zeros,
//! and the attention vectors `a ~ N(0, 0.1^2)` as in the PyTorch reference: they are vectors,
//! not matrices, so orthogonality means nothing for them, and small values start attention
//! near uniform.

use crate::autodiff::ops::edge_attention::EdgeGraph;
use crate::autodiff::{Indices, Real, Tape, Var};

use super::error::Result;
use super::init::{tensor, Init, GAIN_HIDDEN};
use super::params::{Bound, ParamId, ParamStore};

/// A graph's edge structure as the layers see it.
#[derive(Debug, Clone, Copy)]
pub struct Edges<'a> {
    /// Edge sources.
    pub src: &'a Indices,
    /// Edge destinations (receiving nodes).
    pub dst: &'a Indices,
    /// Number of nodes.
    pub num_nodes: usize,
}

/// The outputs of a DEGAT layer.
#[derive(Debug, Clone, Copy)]
pub struct DegatOutput {
    /// New node embeddings `[n, heads dh]`.
    pub h: Var,
    /// Attention weights `[E, heads]` (each node's incoming weights sum to 1 per head), a
    /// constant of the tape: no gradient flows through them.
    pub alpha: Var,
}

/// One DEGAT layer.
///
/// On a 3-node path with self-loops, each node's incoming attention weights sum to 1 per head,
/// and node 0, whose only incoming edge is its self-loop, attends to itself with weight 1:
///
/// ```
/// use mmdegat::autodiff::{Indices, Tape, Tensor};
/// use mmdegat::nn::degat::{DegatLayer, Edges};
/// use mmdegat::nn::{init::Init, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// // 2 node features, 1 edge feature, output 4 = 2 heads x 2.
/// let layer = DegatLayer::new(&mut store, &mut Init::new(0), "g", 2, 1, 4, 2).unwrap();
/// let src: Indices = vec![0, 1, 2, 0, 1].into(); // self-loops, then 0 -> 1 and 1 -> 2
/// let dst: Indices = vec![0, 1, 2, 1, 2].into();
/// let mut tape = Tape::inference();
/// let p = store.bind(&mut tape);
/// let x = tape.constant(Tensor::from_shape_vec(vec![3, 2], vec![1.0, 0.0, 0.0, 1.0, 1.0, 1.0]).unwrap());
/// let e = tape.constant(Tensor::from_shape_vec(vec![5, 1], vec![0.0, 0.0, 0.0, 0.5, -0.5]).unwrap());
/// let out = layer.forward(&mut tape, &p, x, e, Edges { src: &src, dst: &dst, num_nodes: 3 }).unwrap();
/// assert_eq!(tape.shape(out.h), &[3, 4]);
/// let a = tape.value(out.alpha); // [E, heads], edge order
/// for h in 0..2 {
///     assert!((a[[0, h]] - 1.0).abs() < 1e-12); // node 0: its self-loop only
///     assert!((a[[1, h]] + a[[3, h]] - 1.0).abs() < 1e-12); // node 1: 1 -> 1 and 0 -> 1
///     assert!((a[[2, h]] + a[[4, h]] - 1.0).abs() < 1e-12); // node 2: 2 -> 2 and 1 -> 2
/// }
/// ```
#[derive(Debug, Clone)]
pub struct DegatLayer {
    /// `W`, `[2 d_in + d_edge, heads dh]`: rows for `h_i`, then `h_j`, then `e_ij`.
    pub w: ParamId,
    /// `b`, `[heads dh]`.
    pub b: ParamId,
    /// Attention vectors `[heads, dh]`.
    pub a: ParamId,
    /// Node input width.
    pub d_in: usize,
    /// Edge feature width.
    pub d_edge: usize,
    /// Heads.
    pub heads: usize,
    /// Width per head.
    pub dh: usize,
}

impl DegatLayer {
    /// Registers `{name}.w`, `{name}.b`, `{name}.a`; output width is `d_out = heads dh`.
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_in: usize,
        d_edge: usize,
        d_out: usize,
        heads: usize,
    ) -> Result<Self> {
        let rows = 2 * d_in + d_edge;
        let w = store.add(format!("{name}.w"), tensor(&[rows, d_out], &init.orthogonal(rows, d_out, GAIN_HIDDEN)))?;
        let b = store.add(format!("{name}.b"), tensor(&[d_out], &vec![0.0; d_out]))?;
        let dh = d_out / heads;
        let a = store.add(format!("{name}.a"), tensor(&[heads, dh], &init.normal(heads * dh, 0.1)))?;
        Ok(DegatLayer { w, b, a, d_in, d_edge, heads, dh })
    }

    /// Output width.
    pub fn d_out(&self) -> usize {
        self.heads * self.dh
    }

    /// Runs the layer on node embeddings `h [n, d_in]` and edge features `e [E, d_edge]`.
    /// The returned attention weights are a constant of the tape (no gradient through them).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, h: Var, e: Var, g: Edges<'_>) -> Result<DegatOutput> {
        let d_in = self.d_in;
        // W's row blocks: h_i (receiver), h_j (sender), e_ij.
        let w = p.var(self.w);
        let w_i = tape.slice(w, 0, 0, d_in)?;
        let w_j = tape.slice(w, 0, d_in, 2 * d_in)?;
        let w_e = tape.slice(w, 0, 2 * d_in, 2 * d_in + self.d_edge)?;
        let zi = tape.matmul(h, w_i)?;
        let zi = tape.add(zi, p.var(self.b))?;
        let zj = tape.matmul(h, w_j)?;
        let (agg, alpha) =
            tape.edge_attention([zi, zj, e, w_e, p.var(self.a)], EdgeGraph::new(g.src, g.dst, g.num_nodes), T::c(0.2))?;
        Ok(DegatOutput { h: tape.elu(agg, T::one()), alpha })
    }
}

/// The two-layer DEGAT node encoder: `h = DEGAT2(DEGAT1(x))`.
///
/// One `hidden`-wide embedding per node; the last step is an ELU (alpha 1), so every entry
/// exceeds -1:
///
/// ```
/// use mmdegat::autodiff::{Indices, Tape, Tensor};
/// use mmdegat::nn::degat::{DegatEncoder, Edges};
/// use mmdegat::nn::{init::Init, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let enc = DegatEncoder::new(&mut store, &mut Init::new(0), "degat", 2, 1, 4, 2).unwrap();
/// let (src, dst): (Indices, Indices) = (vec![0, 1, 2, 0].into(), vec![0, 1, 2, 1].into());
/// let mut tape = Tape::inference();
/// let p = store.bind(&mut tape);
/// let x = tape.constant(Tensor::from_shape_vec(vec![3, 2], vec![1.0, -1.0, 0.5, 2.0, -2.0, 0.0]).unwrap());
/// let e = tape.constant(Tensor::from_shape_vec(vec![4, 1], vec![0.0, 0.0, 0.0, 1.0]).unwrap());
/// let h = enc.forward(&mut tape, &p, x, e, Edges { src: &src, dst: &dst, num_nodes: 3 }).unwrap();
/// assert_eq!(tape.shape(h), &[3, 4]);
/// assert!(tape.value(h).iter().all(|&v| v > -1.0));
/// ```
#[derive(Debug, Clone)]
pub struct DegatEncoder {
    /// The layers.
    pub layers: [DegatLayer; 2],
}

impl DegatEncoder {
    /// Registers `{name}.l1` (`d_node -> hidden`) and `{name}.l2` (`hidden -> hidden`).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_node: usize,
        d_edge: usize,
        hidden: usize,
        heads: usize,
    ) -> Result<Self> {
        let l1 = DegatLayer::new(store, init, &format!("{name}.l1"), d_node, d_edge, hidden, heads)?;
        let l2 = DegatLayer::new(store, init, &format!("{name}.l2"), hidden, d_edge, hidden, heads)?;
        Ok(DegatEncoder { layers: [l1, l2] })
    }

    /// Node embeddings `[n, hidden]`.
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, x: Var, e: Var, g: Edges<'_>) -> Result<Var> {
        let h = self.layers[0].forward(tape, p, x, e, g)?.h;
        Ok(self.layers[1].forward(tape, p, h, e, g)?.h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::autodiff::Tensor;
    use crate::nn::testing::{gradcheck, permuted, small_graphs};

    fn layer(store: &mut ParamStore<f64>, d_in: usize) -> DegatLayer {
        DegatLayer::new(store, &mut Init::new(7), "g", d_in, 3, 4, 2).unwrap()
    }

    /// (d_in, d_out): a concatenation wider than the output (2 x 3 + 3 > 4), as in the second
    /// layer, and one narrower (2 x 1 + 3 < 8), as in the first. There is one code path since
    /// the fused attention op; both shapes stay covered.
    const PATHS: [(usize, usize); 2] = [(3, 4), (1, 8)];

    #[test]
    fn degat_gradient_wrt_nodes_edges_and_parameters() {
        for (d_in, d_out) in PATHS {
            let gb = small_graphs(1, 2, 6, d_in);
            let mut store = ParamStore::<f64>::new();
            let l = DegatLayer::new(&mut store, &mut Init::new(7), "g", d_in, 3, d_out, 2).unwrap();
            let mut inputs = store.values().to_vec();
            inputs[1] = Gen::new(3).uniform(&[d_out], -0.3, 0.3);
            inputs[2] = Gen::new(4).uniform(&[2, d_out / 2], -1.0, 1.0);
            inputs.push(gb.node_features.clone());
            inputs.push(gb.edge_features.clone());
            let g = Edges { src: &gb.src, dst: &gb.dst, num_nodes: gb.num_nodes() };
            let report =
                gradcheck(&inputs, |t, v| Ok(l.forward(t, &Bound::from_vars(v[..3].to_vec()), v[3], v[4], g)?.h));
            assert!(report.passed(), "{d_in}->{d_out}: {report}");
        }
    }

    /// Eq. 23 by direct loops over nodes and their incoming edges, with `W` applied to the
    /// concatenation `[h_i || h_j || e_ij]` (no block decomposition).
    fn reference(l: &DegatLayer, store: &ParamStore<f64>, gb: &crate::nn::batch::GraphBatch<f64>) -> Tensor<f64> {
        let (w, b, a) = (store.get(l.w), store.get(l.b), store.get(l.a));
        let (n, d_out) = (gb.num_nodes(), l.d_out());
        let mut out = Tensor::zeros(vec![n, d_out]);
        for i in 0..n {
            let incoming: Vec<usize> = (0..gb.num_edges()).filter(|&k| gb.dst[k] == i).collect();
            let z: Vec<Vec<f64>> = incoming
                .iter()
                .map(|&k| {
                    let j = gb.src[k];
                    let mut cat: Vec<f64> = gb.node_features.index_axis(ndarray::Axis(0), i).iter().copied().collect();
                    cat.extend(gb.node_features.index_axis(ndarray::Axis(0), j).iter());
                    cat.extend(gb.edge_features.index_axis(ndarray::Axis(0), k).iter());
                    (0..d_out).map(|c| b[c] + cat.iter().enumerate().map(|(r, x)| x * w[[r, c]]).sum::<f64>()).collect()
                })
                .collect();
            for h in 0..l.heads {
                let lrelu = |x: f64| if x > 0.0 { x } else { 0.2 * x };
                let score: Vec<f64> =
                    z.iter().map(|zk| (0..l.dh).map(|d| a[[h, d]] * lrelu(zk[h * l.dh + d])).sum()).collect();
                let m = score.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let den: f64 = score.iter().map(|s| (s - m).exp()).sum();
                for d in 0..l.dh {
                    let c = h * l.dh + d;
                    let agg: f64 = z.iter().zip(&score).map(|(zk, s)| (s - m).exp() / den * zk[c]).sum();
                    out[[i, c]] = if agg > 0.0 { agg } else { agg.exp_m1() };
                }
            }
        }
        out
    }

    #[test]
    fn degat_matches_equation_23_computed_directly() {
        for (d_in, d_out) in PATHS {
            let gb = small_graphs(6, 2, 6, d_in);
            let mut store = ParamStore::<f64>::new();
            let l = DegatLayer::new(&mut store, &mut Init::new(7), "g", d_in, 3, d_out, 2).unwrap();
            store.values_mut()[1] = Gen::new(3).uniform(&[d_out], -0.3, 0.3);
            store.values_mut()[2] = Gen::new(4).uniform(&[2, d_out / 2], -1.0, 1.0);
            let mut tape = Tape::inference();
            let p = store.bind(&mut tape);
            let (x, e) = (tape.constant(gb.node_features.clone()), tape.constant(gb.edge_features.clone()));
            let out = l.forward(&mut tape, &p, x, e, Edges { src: &gb.src, dst: &gb.dst, num_nodes: gb.num_nodes() });
            let got = tape.value(out.unwrap().h).clone();
            let want = reference(&l, &store, &gb);
            let diff = (&got - &want).mapv(f64::abs);
            assert!(diff.iter().all(|&d| d < 1e-12), "{d_in}->{d_out}: {diff}");
        }
    }

    #[test]
    fn attention_of_every_node_sums_to_one_and_isolated_nodes_attend_to_themselves() {
        let gb = small_graphs(2, 3, 7, 3);
        let mut store = ParamStore::<f64>::new();
        let l = layer(&mut store, 3);
        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let (x, e) = (tape.constant(gb.node_features.clone()), tape.constant(gb.edge_features.clone()));
        let g = Edges { src: &gb.src, dst: &gb.dst, num_nodes: gb.num_nodes() };
        let out = l.forward(&mut tape, &p, x, e, g).unwrap();
        let alpha = tape.value(out.alpha);
        let mut sums = Tensor::<f64>::zeros(vec![gb.num_nodes(), 2]);
        let mut incoming = vec![0; gb.num_nodes()];
        for (k, &d) in gb.dst.iter().enumerate() {
            incoming[d] += 1;
            for h in 0..2 {
                sums[[d, h]] += alpha[[k, h]];
            }
        }
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-12), "{sums}");
        // The isolated last node of each graph: one incoming edge (its self-loop), weight 1.
        for gidx in 0..3 {
            assert_eq!(incoming[gidx * 7 + 6], 1);
        }
        // Attention is not uniform: the scores depend on the features.
        assert!(alpha.iter().any(|&a| a > 0.0 && a < 1.0 && (a - 0.5).abs() > 1e-3));
    }

    #[test]
    fn degat_is_equivariant_to_node_and_edge_permutations() {
        let gb = small_graphs(3, 2, 6, 8);
        let mut store = ParamStore::<f64>::new();
        let enc = DegatEncoder::new(&mut store, &mut Init::new(1), "d", 8, 3, 8, 2).unwrap();
        let run = |gb: &crate::nn::batch::GraphBatch<f64>| {
            let mut tape = Tape::inference();
            let p = store.bind(&mut tape);
            let (x, e) = (tape.constant(gb.node_features.clone()), tape.constant(gb.edge_features.clone()));
            let g = Edges { src: &gb.src, dst: &gb.dst, num_nodes: gb.num_nodes() };
            let h = enc.forward(&mut tape, &p, x, e, g).unwrap();
            tape.value(h).clone()
        };
        let (perm_gb, node_perm) = permuted(&gb, 11);
        let (h, hp) = (run(&gb), run(&perm_gb));
        // Row k of the permuted output is row node_perm[k] of the original.
        for (k, &old) in node_perm.iter().enumerate() {
            for c in 0..8 {
                assert!((hp[[k, c]] - h[[old, c]]).abs() < 1e-12);
            }
        }
        assert!(h.iter().any(|v| v.abs() > 1e-3), "a non-trivial output");
    }
}
