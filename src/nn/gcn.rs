//! The graph convolution layer of the GCN-PPO baseline (Kipf & Welling), with the self-loops
//! already in the edge list:
//!
//! ```text
//! deg_i  = number of incoming edges of i (its self-loop included)
//! norm_e = 1 / sqrt(deg_src deg_dst)
//! h_i'   = ReLU( sum over edges e = (j -> i) of norm_e (W h_j + b) )
//! ```
//!
//! as in the PyTorch reference (the bias is inside the normalised sum). Edge features are not
//! used. The normalisation depends on the graph only, so it is computed once per forward
//! ([`gcn_norm`]) and shared by both layers.

use crate::autodiff::{Real, Tape, Tensor, Var};

use super::degat::Edges;
use super::error::Result;
use super::init::{Init, GAIN_HIDDEN};
use super::linear::Linear;
use super::params::{Bound, ParamStore};

/// `norm_e = 1 / sqrt(deg_src deg_dst)` for every edge, as an `[E, 1]` tensor. Every node that
/// is an endpoint has at least one incoming edge (its self-loop), so no degree is zero.
pub fn gcn_norm<T: Real>(g: Edges<'_>) -> Tensor<T> {
    let mut deg = vec![0usize; g.num_nodes];
    for &d in g.dst.iter() {
        deg[d] += 1;
    }
    let norm: Vec<T> =
        g.src.iter().zip(g.dst.iter()).map(|(&s, &d)| T::c(1.0 / ((deg[s].max(1) * deg[d]) as f64).sqrt())).collect();
    Tensor::from_shape_vec(vec![norm.len(), 1], norm).expect("one norm per edge")
}

/// One GCN layer.
#[derive(Debug, Clone)]
pub struct GcnLayer {
    /// `W h + b`.
    pub lin: Linear,
}

impl GcnLayer {
    /// Registers `{name}.w`, `{name}.b` (orthogonal, gain sqrt 2; zeros).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_in: usize,
        d_out: usize,
    ) -> Result<Self> {
        Ok(GcnLayer { lin: Linear::new(store, init, name, d_in, d_out, GAIN_HIDDEN, true)? })
    }

    /// Runs the layer on `h [n, d_in]`; `norm` is [`gcn_norm`] of the same edges (a constant).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, h: Var, norm: Var, g: Edges<'_>) -> Result<Var> {
        let hw = self.lin.forward(tape, p, h)?;
        // sum over edges j -> i of norm_e (W h_j + b): one sparse-dense product.
        let agg = tape.spmm(hw, norm, g.src, g.dst, g.num_nodes)?;
        Ok(tape.relu(agg))
    }
}

/// Two GCN layers.
///
/// Messages travel along edges only: changing node 0's features leaves the embedding of node 2,
/// which has only its self-loop, exactly as it was (and ReLU keeps every entry non-negative):
///
/// ```
/// use mmdegat::autodiff::{Indices, Tape, Tensor};
/// use mmdegat::nn::{degat::Edges, gcn::GcnEncoder, init::Init, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let gcn = GcnEncoder::new(&mut store, &mut Init::new(0), "gcn", 2, 4).unwrap();
/// // 0 <-> 1, and a self-loop on each of 0, 1, 2.
/// let (src, dst): (Indices, Indices) = (vec![0, 1, 0, 1, 2].into(), vec![1, 0, 0, 1, 2].into());
/// let g = Edges { src: &src, dst: &dst, num_nodes: 3 };
/// let run = |x: Vec<f64>| {
///     let mut tape = Tape::inference();
///     let p = store.bind(&mut tape);
///     let x = tape.constant(Tensor::from_shape_vec(vec![3, 2], x).unwrap());
///     let h = gcn.forward(&mut tape, &p, x, g).unwrap();
///     tape.value(h).clone()
/// };
/// let a = run(vec![1.0, 0.0, 0.0, 1.0, 0.5, -0.5]);
/// let b = run(vec![-3.0, 2.0, 0.0, 1.0, 0.5, -0.5]);
/// assert_eq!(a.shape(), &[3, 4]);
/// assert_eq!(a.as_slice().unwrap()[8..], b.as_slice().unwrap()[8..]); // row 2
/// assert_ne!(a.as_slice().unwrap()[..8], b.as_slice().unwrap()[..8]); // rows 0 and 1 see the change
/// assert!(a.iter().all(|&v| v >= 0.0) && a.as_slice().unwrap()[8..].iter().any(|&v| v > 0.0));
/// ```
#[derive(Debug, Clone)]
pub struct GcnEncoder {
    /// The layers.
    pub layers: [GcnLayer; 2],
}

impl GcnEncoder {
    /// Registers `{name}.l1` (`d_node -> hidden`) and `{name}.l2` (`hidden -> hidden`).
    pub fn new<T: Real>(
        store: &mut ParamStore<T>,
        init: &mut Init,
        name: &str,
        d_node: usize,
        hidden: usize,
    ) -> Result<Self> {
        let l1 = GcnLayer::new(store, init, &format!("{name}.l1"), d_node, hidden)?;
        let l2 = GcnLayer::new(store, init, &format!("{name}.l2"), hidden, hidden)?;
        Ok(GcnEncoder { layers: [l1, l2] })
    }

    /// Node embeddings `[n, hidden]`.
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, x: Var, g: Edges<'_>) -> Result<Var> {
        let norm = tape.constant(gcn_norm(g));
        let h = self.layers[0].forward(tape, p, x, norm, g)?;
        self.layers[1].forward(tape, p, h, norm, g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::{gradcheck, permuted, small_graphs};

    #[test]
    fn gcn_gradient_wrt_nodes_and_parameters() {
        let gb = small_graphs(4, 2, 6, 3);
        let mut store = ParamStore::<f64>::new();
        let enc = GcnEncoder::new(&mut store, &mut Init::new(2), "gcn", 3, 4).unwrap();
        let mut inputs = store.values().to_vec();
        inputs[1] = Gen::new(1).uniform(&[4], -0.3, 0.3);
        inputs[3] = Gen::new(2).uniform(&[4], -0.3, 0.3);
        inputs.push(gb.node_features.clone());
        let g = Edges { src: &gb.src, dst: &gb.dst, num_nodes: gb.num_nodes() };
        let report = gradcheck(&inputs, |t, v| enc.forward(t, &Bound::from_vars(v[..4].to_vec()), v[4], g));
        assert!(report.passed(), "{report}");
    }

    #[test]
    fn norm_matches_degrees_by_hand() {
        // 0 -> 1, 1 -> 0 plus self-loops on 0, 1, 2: deg = [2, 2, 1].
        let src: crate::autodiff::Indices = vec![0, 1, 0, 1, 2].into();
        let dst: crate::autodiff::Indices = vec![1, 0, 0, 1, 2].into();
        let n = gcn_norm::<f64>(Edges { src: &src, dst: &dst, num_nodes: 3 });
        assert_eq!(n.as_slice().unwrap(), &[0.5, 0.5, 0.5, 0.5, 1.0]);
    }

    #[test]
    fn gcn_layer_matches_the_normalised_sum_computed_directly() {
        let gb = small_graphs(7, 2, 5, 3);
        let mut store = ParamStore::<f64>::new();
        let layer = GcnLayer::new(&mut store, &mut Init::new(4), "l", 3, 4).unwrap();
        store.values_mut()[1] = Gen::new(5).uniform(&[4], -0.3, 0.3);
        let (w, b) = (store.values()[0].clone(), store.values()[1].clone());
        let g = Edges { src: &gb.src, dst: &gb.dst, num_nodes: gb.num_nodes() };
        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let x = tape.constant(gb.node_features.clone());
        let norm = tape.constant(gcn_norm(g));
        let h = layer.forward(&mut tape, &p, x, norm, g).unwrap();
        let got = tape.value(h);
        let deg = |v: usize| gb.dst.iter().filter(|&&d| d == v).count() as f64;
        for i in 0..gb.num_nodes() {
            for c in 0..4 {
                let sum: f64 = (0..gb.num_edges())
                    .filter(|&k| gb.dst[k] == i)
                    .map(|k| {
                        let j = gb.src[k];
                        let wh = b[c] + (0..3).map(|r| gb.node_features[[j, r]] * w[[r, c]]).sum::<f64>();
                        wh / (deg(j) * deg(i)).sqrt()
                    })
                    .sum();
                assert!((got[[i, c]] - sum.max(0.0)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn gcn_is_equivariant_to_node_and_edge_permutations() {
        let gb = small_graphs(5, 2, 6, 8);
        let mut store = ParamStore::<f64>::new();
        let enc = GcnEncoder::new(&mut store, &mut Init::new(3), "gcn", 8, 6).unwrap();
        let run = |gb: &crate::nn::batch::GraphBatch<f64>| {
            let mut tape = Tape::inference();
            let p = store.bind(&mut tape);
            let x = tape.constant(gb.node_features.clone());
            let h = enc.forward(&mut tape, &p, x, Edges { src: &gb.src, dst: &gb.dst, num_nodes: gb.num_nodes() });
            tape.value(h.unwrap()).clone()
        };
        let (pg, old) = permuted(&gb, 8);
        let (h, hp) = (run(&gb), run(&pg));
        for (k, &o) in old.iter().enumerate() {
            for c in 0..6 {
                assert!((hp[[k, c]] - h[[o, c]]).abs() < 1e-12);
            }
        }
        assert!(h.iter().any(|v| v.abs() > 1e-3));
    }
}
