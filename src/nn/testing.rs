//! Test support shared by the layer tests: the gradient checker over functions that return
//! [`NnError`]s, and small random graph batches with the features the checks need (different
//! edge counts per graph, an isolated node).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::autodiff::checks::Gen;
use crate::autodiff::{AutodiffError, GradCheck, GradReport, Tape, Tensor, Var};

use super::batch::{Graph, GraphBatch};
use super::error::{NnError, Result};

/// Runs the default f64 gradient check of `f` at `inputs`; a non-autodiff error fails the test.
pub fn gradcheck(inputs: &[Tensor<f64>], f: impl Fn(&mut Tape<f64>, &[Var]) -> Result<Var>) -> GradReport {
    GradCheck::default()
        .run(
            |t, v| {
                f(t, v).map_err(|e| match e {
                    NnError::Autodiff(a) => a,
                    other => AutodiffError::Invalid { op: "nn", reason: other.to_string() },
                })
            },
            inputs,
        )
        .expect("the checked function runs")
}

/// `num_graphs` random graphs of `nodes` nodes with `node_dim`-d features: node 0 of every
/// graph connects to random others (both ways) with graph-dependent edge counts, the last node
/// of every graph is isolated (self-loop only), and every node has a self-loop.
pub fn small_graphs(seed: u64, num_graphs: usize, nodes: usize, node_dim: usize) -> GraphBatch<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gen = Gen::new(seed);
    let graphs: Vec<Graph<f64>> = (0..num_graphs)
        .map(|g| {
            let (mut src, mut dst) = (Vec::new(), Vec::new());
            // Graph g gets g + 2 hub edges (pairs), among nodes 1..nodes-1.
            for _ in 0..(g + 2) {
                let j = rng.random_range(1..nodes - 1);
                src.extend([0, j]);
                dst.extend([j, 0]);
            }
            // One extra edge between two non-hub nodes, so not everything is a star.
            src.push(1);
            dst.push(2.min(nodes - 2));
            src.extend(0..nodes);
            dst.extend(0..nodes);
            let e = src.len();
            let mut edge = gen.uniform(&[e, 3], -1.0, 1.0);
            for i in e - nodes..e {
                edge.index_axis_mut(ndarray::Axis(0), i).fill(0.0);
            }
            Graph { node_features: gen.uniform(&[nodes, node_dim], -1.0, 1.0), src, dst, edge_features: edge }
        })
        .collect();
    GraphBatch::from_graphs(&graphs).expect("valid test graphs")
}

/// `gb` with the nodes of every graph shuffled (within the graph) and all edges shuffled,
/// features moved along; also returns `old[k]`, the original index of new node `k`.
pub fn permuted(gb: &GraphBatch<f64>, seed: u64) -> (GraphBatch<f64>, Vec<usize>) {
    use rand::seq::SliceRandom;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let npg = gb.nodes_per_graph;
    let mut old = Vec::with_capacity(gb.num_nodes());
    for g in 0..gb.num_graphs {
        let mut p: Vec<usize> = (g * npg..(g + 1) * npg).collect();
        p.shuffle(&mut rng);
        old.extend(p);
    }
    let mut new_of = vec![0; old.len()];
    for (k, &o) in old.iter().enumerate() {
        new_of[o] = k;
    }
    let mut edges: Vec<usize> = (0..gb.num_edges()).collect();
    edges.shuffle(&mut rng);
    let nodes = gb.node_features.select(ndarray::Axis(0), &old);
    let efeat = gb.edge_features.select(ndarray::Axis(0), &edges);
    let src: Vec<usize> = edges.iter().map(|&e| new_of[gb.src[e]]).collect();
    let dst: Vec<usize> = edges.iter().map(|&e| new_of[gb.dst[e]]).collect();
    let out =
        GraphBatch::new(nodes, src.into(), dst.into(), efeat, gb.num_graphs, npg).expect("a permutation is valid");
    (out, old)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_graphs_have_different_edge_counts_and_isolated_nodes() {
        let gb = small_graphs(1, 3, 6, 2);
        let counts: Vec<usize> = (0..3).map(|g| gb.graph(g).src.len()).collect();
        assert!(counts.windows(2).all(|w| w[0] != w[1]), "{counts:?}");
        for g in 0..3 {
            let last = g * 6 + 5;
            let touching = gb.src.iter().zip(gb.dst.iter()).filter(|(&s, &d)| s == last || d == last).count();
            assert_eq!(touching, 1, "graph {g}: only the self-loop");
        }
        let (p, old) = permuted(&gb, 2);
        assert_ne!(old, (0..18).collect::<Vec<_>>());
        assert_eq!(p.num_edges(), gb.num_edges());
    }
}
