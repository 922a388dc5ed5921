//! Batched observations as plain arrays (no dependency on `env`).
//!
//! A batch of graphs is their *disjoint union*: node rows of graph 0, then graph 1, ...;
//! edge endpoints are offset to the union's node numbering; `node_graph` maps every node to its
//! graph. Every graph has the same node count (K UAVs + N users + M stations), so node
//! embeddings reshape to `[B, nodes_per_graph, d]` tokens, but edge counts differ per graph and
//! layers never assume otherwise. An edge runs `src -> dst`: messages flow to `dst` (the
//! receiving node `i` of eq. 23), and every node's self-loop must be in the edge list.

use crate::autodiff::{Indices, Real, Tensor};

use super::error::{NnError, Result};

/// One graph: nodes `0..n`, edges `src[e] -> dst[e]` (self-loops included).
#[derive(Debug, Clone, PartialEq)]
pub struct Graph<T: Real> {
    /// Node features `[n, node_dim]`.
    pub node_features: Tensor<T>,
    /// Edge sources.
    pub src: Vec<usize>,
    /// Edge destinations (the receiving nodes).
    pub dst: Vec<usize>,
    /// Edge features `[E, edge_dim]`.
    pub edge_features: Tensor<T>,
}

/// A disjoint union of graphs with the same node count.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphBatch<T: Real> {
    /// Node features `[total_nodes, node_dim]`.
    pub node_features: Tensor<T>,
    /// Edge sources in union numbering.
    pub src: Indices,
    /// Edge destinations in union numbering.
    pub dst: Indices,
    /// Edge features `[E, edge_dim]`.
    pub edge_features: Tensor<T>,
    /// The graph of every node (`node / nodes_per_graph`).
    pub node_graph: Indices,
    /// Number of graphs.
    pub num_graphs: usize,
    /// Nodes in each graph.
    pub nodes_per_graph: usize,
}

fn bad(msg: String) -> NnError {
    NnError::Batch(msg)
}

impl<T: Real> GraphBatch<T> {
    /// A batch from its parts, validated: shapes agree, indices are in range, `node_graph`
    /// is `node / nodes_per_graph`, edges stay inside their graph.
    pub fn new(
        node_features: Tensor<T>,
        src: Indices,
        dst: Indices,
        edge_features: Tensor<T>,
        num_graphs: usize,
        nodes_per_graph: usize,
    ) -> Result<Self> {
        let n = num_graphs * nodes_per_graph;
        if node_features.ndim() != 2 || node_features.shape()[0] != n {
            return Err(bad(format!(
                "node features {:?} must be [{num_graphs} graphs x {nodes_per_graph} nodes, d]",
                node_features.shape()
            )));
        }
        if src.len() != dst.len() || edge_features.ndim() != 2 || edge_features.shape()[0] != src.len() {
            return Err(bad(format!(
                "{} sources, {} destinations and edge features {:?} must agree",
                src.len(),
                dst.len(),
                edge_features.shape()
            )));
        }
        for (e, (&s, &d)) in src.iter().zip(dst.iter()).enumerate() {
            if s >= n || d >= n {
                return Err(bad(format!("edge {e} ({s} -> {d}) leaves the {n} nodes")));
            }
            if s / nodes_per_graph != d / nodes_per_graph {
                return Err(bad(format!("edge {e} ({s} -> {d}) joins two graphs")));
            }
        }
        let node_graph: Indices = (0..n).map(|i| i / nodes_per_graph).collect::<Vec<_>>().into();
        Ok(GraphBatch {
            node_features: node_features.as_standard_layout().into_owned(),
            src,
            dst,
            edge_features: edge_features.as_standard_layout().into_owned(),
            node_graph,
            num_graphs,
            nodes_per_graph,
        })
    }

    /// The disjoint union of `graphs`, which must all have the same node count and feature widths.
    pub fn from_graphs(graphs: &[Graph<T>]) -> Result<Self> {
        let Some(first) = graphs.first() else { return Err(bad("no graphs".into())) };
        let (npg, nd) = (first.node_features.shape()[0], first.node_features.shape().get(1).copied().unwrap_or(0));
        let ed = first.edge_features.shape().get(1).copied().unwrap_or(0);
        let (mut nodes, mut src, mut dst, mut edges) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (g, graph) in graphs.iter().enumerate() {
            let e = graph.src.len();
            if graph.node_features.shape() != [npg, nd] || graph.edge_features.shape() != [e, ed] {
                return Err(bad(format!(
                    "graph {g}: nodes {:?} / edges {:?}, expected [{npg}, {nd}] / [{e}, {ed}]",
                    graph.node_features.shape(),
                    graph.edge_features.shape()
                )));
            }
            if graph.dst.len() != e {
                return Err(bad(format!("graph {g}: {e} sources but {} destinations", graph.dst.len())));
            }
            if let Some(&v) = graph.src.iter().chain(&graph.dst).find(|&&v| v >= npg) {
                return Err(bad(format!("graph {g}: edge endpoint {v} beyond its {npg} nodes")));
            }
            nodes.extend(graph.node_features.iter().copied());
            edges.extend(graph.edge_features.iter().copied());
            src.extend(graph.src.iter().map(|&s| s + g * npg));
            dst.extend(graph.dst.iter().map(|&d| d + g * npg));
        }
        let (b, e) = (graphs.len(), src.len());
        let nodes = Tensor::from_shape_vec(vec![b * npg, nd], nodes).map_err(|e| bad(e.to_string()))?;
        let edges = Tensor::from_shape_vec(vec![e, ed], edges).map_err(|e| bad(e.to_string()))?;
        GraphBatch::new(nodes, src.into(), dst.into(), edges, b, npg)
    }

    /// Total number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.num_graphs * self.nodes_per_graph
    }

    /// Total number of edges.
    pub fn num_edges(&self) -> usize {
        self.src.len()
    }

    /// Graph `g` alone (node and edge numbering from 0).
    pub fn graph(&self, g: usize) -> Graph<T> {
        let npg = self.nodes_per_graph;
        let lo = g * npg;
        let edges: Vec<usize> = (0..self.num_edges()).filter(|&e| self.dst[e] / npg == g).collect();
        let rows = |t: &Tensor<T>, idx: &[usize]| t.select(ndarray::Axis(0), idx);
        Graph {
            node_features: rows(&self.node_features, &(lo..lo + npg).collect::<Vec<_>>()),
            src: edges.iter().map(|&e| self.src[e] - lo).collect(),
            dst: edges.iter().map(|&e| self.dst[e] - lo).collect(),
            edge_features: rows(&self.edge_features, &edges),
        }
    }
}

/// A batch of images `[B, C, H, W]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageBatch<T: Real> {
    /// The pixels.
    pub data: Tensor<T>,
}

impl<T: Real> ImageBatch<T> {
    /// A batch from a 4-D tensor.
    pub fn new(data: Tensor<T>) -> Result<Self> {
        if data.ndim() != 4 {
            return Err(bad(format!("images {:?} must be [B, C, H, W]", data.shape())));
        }
        Ok(ImageBatch { data: data.as_standard_layout().into_owned() })
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.data.shape()[0]
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A batch of observations: image and graph of each state, in the same order.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsBatch<T: Real> {
    /// The images.
    pub images: ImageBatch<T>,
    /// The graphs.
    pub graphs: GraphBatch<T>,
}

impl<T: Real> ObsBatch<T> {
    /// Pairs images and graphs; both must hold the same number of states.
    pub fn new(images: ImageBatch<T>, graphs: GraphBatch<T>) -> Result<Self> {
        if images.len() != graphs.num_graphs {
            return Err(bad(format!("{} images but {} graphs", images.len(), graphs.num_graphs)));
        }
        Ok(ObsBatch { images, graphs })
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.graphs.num_graphs
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// State `b` alone, as a batch of one.
    pub fn single(&self, b: usize) -> Result<Self> {
        let img = self.images.data.slice_axis(ndarray::Axis(0), ndarray::Slice::from(b..b + 1)).to_owned();
        ObsBatch::new(ImageBatch::new(img)?, GraphBatch::from_graphs(&[self.graphs.graph(b)])?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(n: usize, edges: &[(usize, usize)]) -> Graph<f64> {
        Graph {
            node_features: Tensor::zeros(vec![n, 2]),
            src: edges.iter().map(|e| e.0).collect(),
            dst: edges.iter().map(|e| e.1).collect(),
            edge_features: Tensor::zeros(vec![edges.len(), 3]),
        }
    }

    #[test]
    fn union_offsets_edges_and_splits_back() {
        let a = graph(3, &[(0, 1), (0, 0), (1, 1), (2, 2)]);
        let b = graph(3, &[(2, 0), (0, 2), (0, 0), (1, 1), (2, 2)]);
        let u = GraphBatch::from_graphs(&[a.clone(), b.clone()]).unwrap();
        assert_eq!(&*u.src, &[0, 0, 1, 2, 5, 3, 3, 4, 5]);
        assert_eq!(&*u.node_graph, &[0, 0, 0, 1, 1, 1]);
        assert_eq!((u.num_nodes(), u.num_edges()), (6, 9));
        assert_eq!(u.graph(0), a);
        assert_eq!(u.graph(1), b);
    }

    #[test]
    fn malformed_batches_are_errors() {
        assert!(GraphBatch::from_graphs(&[graph(3, &[(0, 3)])]).is_err(), "endpoint out of range");
        assert!(GraphBatch::from_graphs(&[graph(3, &[]), graph(2, &[])]).is_err(), "node counts differ");
        assert!(GraphBatch::<f64>::from_graphs(&[]).is_err());
        let u = GraphBatch::from_graphs(&[graph(2, &[]), graph(2, &[])]).unwrap();
        assert!(ObsBatch::new(ImageBatch::new(Tensor::zeros(vec![3, 1, 2, 2])).unwrap(), u).is_err());
        assert!(ImageBatch::<f32>::new(Tensor::zeros(vec![3, 2])).is_err());
    }
}
