//! The boundary between the simulator and the network: a list of [`env::Observation`]s becomes
//! one batched [`nn::ObsBatch`] (images stacked to `[B, 2, S, S]`, graphs joined as a disjoint
//! union). `env` and `nn` know nothing of each other; this is the only place that knows both.
//!
//! [`env::Observation`]: crate::env::Observation
//! [`nn::ObsBatch`]: crate::nn::ObsBatch

use crate::autodiff::Tensor;
use crate::env::Observation;
use crate::nn::{GraphBatch, ImageBatch, NnError, ObsBatch};

/// Batches observations of the same scenario shape (same K, N, M and image size).
pub fn batch(obs: &[&Observation]) -> Result<ObsBatch<f32>, NnError> {
    let Some(first) = obs.first() else { return Err(NnError::Batch("no observations to batch".into())) };
    let (cells, npg) = (first.image.cells, first.graph.num_nodes());
    let mut pixels = Vec::with_capacity(obs.len() * first.image.data.len());
    let edges: usize = obs.iter().map(|o| o.graph.num_edges()).sum();
    let (node_dim, edge_dim) = (first.graph.node_dim, crate::env::observation::EDGE_FEATURES);
    let (mut nodes, mut efeat) = (Vec::with_capacity(obs.len() * npg * node_dim), Vec::with_capacity(edges * edge_dim));
    let (mut src, mut dst) = (Vec::with_capacity(edges), Vec::with_capacity(edges));
    for (b, o) in obs.iter().enumerate() {
        if o.image.cells != cells || o.graph.num_nodes() != npg || o.graph.node_dim != node_dim {
            return Err(NnError::Batch(format!(
                "observation {b} has a {}-cell image and {} nodes of {} features, the first {cells}, {npg} and {node_dim}",
                o.image.cells,
                o.graph.num_nodes(),
                o.graph.node_dim
            )));
        }
        pixels.extend_from_slice(&o.image.data);
        nodes.extend_from_slice(&o.graph.node_features);
        efeat.extend(o.graph.edge_features.iter().flatten());
        src.extend(o.graph.src.iter().map(|&s| s + b * npg));
        dst.extend(o.graph.dst.iter().map(|&d| d + b * npg));
    }
    let shape_err = |e: ndarray::ShapeError| NnError::Batch(e.to_string());
    let channels = pixels.len() / (obs.len() * cells * cells).max(1);
    let images = Tensor::from_shape_vec(vec![obs.len(), channels, cells, cells], pixels).map_err(shape_err)?;
    let nodes = Tensor::from_shape_vec(vec![obs.len() * npg, node_dim], nodes).map_err(shape_err)?;
    let efeat = Tensor::from_shape_vec(vec![src.len(), edge_dim], efeat).map_err(shape_err)?;
    let graphs = GraphBatch::new(nodes, src.into(), dst.into(), efeat, obs.len(), npg)?;
    ObsBatch::new(ImageBatch::new(images)?, graphs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, ScenarioConfig};

    #[test]
    fn a_batch_holds_every_observation_in_order() {
        let mut env = Env::new(ScenarioConfig::default()).unwrap();
        let (o1, o2) = (env.reset(1), env.reset(2));
        let b = batch(&[&o1, &o2]).unwrap();
        let n = o1.graph.num_nodes();
        assert_eq!(b.len(), 2);
        assert_eq!(b.images.data.shape(), &[2, 2, 64, 64]);
        assert_eq!(b.graphs.num_edges(), o1.graph.num_edges() + o2.graph.num_edges());
        // The second graph's first edge is the first edge of o2, offset by n nodes.
        let e1 = o1.graph.num_edges();
        assert_eq!((b.graphs.src[e1], b.graphs.dst[e1]), (o2.graph.src[0] + n, o2.graph.dst[0] + n));
        assert_eq!(b.graphs.node_features[[n + 3, 4]], o2.graph.node(3)[4]);
        assert_eq!(b.images.data[[1, 0, 10, 20]], o2.image.at(0, 10, 20));
        assert!(batch(&[]).is_err());
    }
}
