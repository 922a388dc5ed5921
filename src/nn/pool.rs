//! Graph readouts: from node embeddings `[n, d]` to one vector per graph `[B, d]`.
//!
//! - [`AttnPool`] (MM-DEGAT, DEGAT-PPO): `s_i = w . tanh(P h_i + b)`, `alpha = softmax of s
//!   over the nodes of each graph`, `pooled_g = sum_i alpha_i h_i`.
//! - [`mean_pool`] (GCN-PPO): the mean of each graph's node embeddings.

use crate::autodiff::{Indices, Real, Tape, Tensor, Var};

use super::error::Result;
use super::init::{Init, GAIN_LINEAR};
use super::linear::Linear;
use super::params::{Bound, ParamStore};

/// Attention pooling's outputs.
#[derive(Debug, Clone, Copy)]
pub struct PoolOutput {
    /// Pooled vectors `[B, d]`.
    pub pooled: Var,
    /// Node weights `[n, 1]` (sum to 1 within each graph).
    pub alpha: Var,
}

/// Attention pooling (module docs).
///
/// Two graphs (nodes 0-1 and 2-4): the weights of each graph's nodes sum to 1, so a graph whose
/// nodes all carry the same embedding pools to exactly that embedding:
///
/// ```
/// use mmdegat::autodiff::{Indices, Tape, Tensor};
/// use mmdegat::nn::{init::Init, pool::AttnPool, ParamStore};
///
/// let mut store = ParamStore::<f64>::new();
/// let pool = AttnPool::new(&mut store, &mut Init::new(0), "pool", 2).unwrap();
/// let node_graph: Indices = vec![0, 0, 1, 1, 1].into();
/// let mut tape = Tape::inference();
/// let p = store.bind(&mut tape);
/// let rows = vec![1.0, -1.0, 0.5, 2.0, 3.0, 4.0, 3.0, 4.0, 3.0, 4.0];
/// let h = tape.constant(Tensor::from_shape_vec(vec![5, 2], rows).unwrap());
/// let out = pool.forward(&mut tape, &p, h, &node_graph, 2).unwrap();
/// let (alpha, pooled) = (tape.value(out.alpha), tape.value(out.pooled));
/// assert_eq!(pooled.shape(), &[2, 2]);
/// assert!((alpha[[0, 0]] + alpha[[1, 0]] - 1.0).abs() < 1e-12);
/// assert!(((2..5).map(|i| alpha[[i, 0]]).sum::<f64>() - 1.0).abs() < 1e-12);
/// assert!((pooled[[1, 0]] - 3.0).abs() < 1e-12 && (pooled[[1, 1]] - 4.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct AttnPool {
    /// `P h + b`.
    pub proj: Linear,
    /// The score vector `w` (`[d, 1]`, no bias).
    pub score: Linear,
}

impl AttnPool {
    /// Registers `{name}.proj` and `{name}.score` (orthogonal, gain 1: `w` is a unit vector).
    pub fn new<T: Real>(store: &mut ParamStore<T>, init: &mut Init, name: &str, d: usize) -> Result<Self> {
        let proj = Linear::new(store, init, &format!("{name}.proj"), d, d, GAIN_LINEAR, true)?;
        let score = Linear::new(store, init, &format!("{name}.score"), d, 1, GAIN_LINEAR, false)?;
        Ok(AttnPool { proj, score })
    }

    /// Pools `h [n, d]`; `node_graph[i]` is the graph of node `i`, graphs `0..num_graphs`.
    pub fn forward<T: Real>(
        &self,
        tape: &mut Tape<T>,
        p: &Bound,
        h: Var,
        node_graph: &Indices,
        num_graphs: usize,
    ) -> Result<PoolOutput> {
        let u = self.proj.forward(tape, p, h)?;
        let u = tape.tanh(u);
        let s = self.score.forward(tape, p, u)?;
        let alpha = tape.segment_softmax(s, node_graph, num_graphs)?;
        let weighted = tape.mul(h, alpha)?;
        let pooled = tape.scatter_add(weighted, node_graph, num_graphs)?;
        Ok(PoolOutput { pooled, alpha })
    }
}

/// The mean of each graph's node rows: `[n, d] -> [num_graphs, d]`. Graphs with no nodes give
/// zeros.
///
/// Rows `[1, 2]`, `[3, 4]` of graph 0 average to `[2, 3]`; graph 1 has no node:
///
/// ```
/// use mmdegat::autodiff::{Indices, Tape, Tensor};
/// use mmdegat::nn::pool::mean_pool;
///
/// let mut tape = Tape::<f64>::inference();
/// let h = tape.constant(Tensor::from_shape_vec(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap());
/// let node_graph: Indices = vec![0, 0].into();
/// let m = mean_pool(&mut tape, h, &node_graph, 2).unwrap();
/// assert_eq!(tape.value(m).shape(), &[2, 2]);
/// assert_eq!(tape.value(m).as_slice().unwrap(), &[2.0, 3.0, 0.0, 0.0]);
/// ```
pub fn mean_pool<T: Real>(tape: &mut Tape<T>, h: Var, node_graph: &Indices, num_graphs: usize) -> Result<Var> {
    let mut count = vec![0usize; num_graphs];
    for &g in node_graph.iter() {
        if let Some(c) = count.get_mut(g) {
            *c += 1;
        }
    }
    let inv: Vec<T> = count.iter().map(|&c| T::c(1.0 / c.max(1) as f64)).collect();
    let inv = tape.constant(Tensor::from_shape_vec(vec![num_graphs, 1], inv).expect("one count per graph"));
    let sum = tape.scatter_add(h, node_graph, num_graphs)?;
    Ok(tape.mul(sum, inv)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    fn groups() -> Indices {
        vec![0, 0, 0, 1, 1, 1, 1].into()
    }

    #[test]
    fn attention_pooling_gradient_and_weights_sum_to_one_per_graph() {
        let mut store = ParamStore::<f64>::new();
        let pool = AttnPool::new(&mut store, &mut Init::new(1), "pool", 4).unwrap();
        let mut inputs = store.values().to_vec();
        inputs[1] = Gen::new(2).uniform(&[4], -0.5, 0.5);
        inputs.push(Gen::new(3).uniform(&[7, 4], -1.0, 1.0));
        let idx = groups();
        let report =
            gradcheck(&inputs, |t, v| Ok(pool.forward(t, &Bound::from_vars(v[..3].to_vec()), v[3], &idx, 2)?.pooled));
        assert!(report.passed(), "{report}");

        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let h = tape.constant(inputs[3].clone());
        let out = pool.forward(&mut tape, &p, h, &idx, 2).unwrap();
        let a = tape.value(out.alpha);
        let (s0, s1) = ((0..3).map(|i| a[[i, 0]]).sum::<f64>(), (3..7).map(|i| a[[i, 0]]).sum::<f64>());
        assert!((s0 - 1.0).abs() < 1e-12 && (s1 - 1.0).abs() < 1e-12, "{s0} {s1}");
        // pooled = sum alpha_i h_i, recomputed by hand for graph 1, column 2.
        let want: f64 = (3..7).map(|i| a[[i, 0]] * inputs[3][[i, 2]]).sum();
        assert!((tape.value(out.pooled)[[1, 2]] - want).abs() < 1e-12);
    }

    #[test]
    fn mean_pool_gradient_and_values() {
        let x = Gen::new(4).uniform(&[7, 3], -1.0, 1.0);
        let idx = groups();
        let report = gradcheck(std::slice::from_ref(&x), |t, v| mean_pool(t, v[0], &idx, 2));
        assert!(report.passed(), "{report}");
        let mut tape = Tape::inference();
        let xv = tape.constant(x.clone());
        let m = mean_pool(&mut tape, xv, &idx, 2).unwrap();
        let want = (3..7).map(|i| x[[i, 1]]).sum::<f64>() / 4.0;
        assert!((tape.value(m)[[1, 1]] - want).abs() < 1e-12);
    }
}
