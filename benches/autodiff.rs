//! Criterion benches of the autodiff engine's hot ops at the sizes MM-DEGAT uses:
//! matmul 256x256 and 64x2048x256 (the image encoder's FC layer at batch 64), conv2d forward and
//! backward on the spec's first layer (batch 64, 2x64x64 -> 16x32x32, k5 s2 p2), and segment
//! softmax over 21k edges x 4 heads (a batch-64 graph's attention), the fused DEGAT edge
//! attention at the same size, and the engine's row kernel (`rowgemm`) against
//! `matrixmultiply` on the model's forward products.
//!
//! Run: `cargo bench --bench autodiff`.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use mmdegat::autodiff::ops::edge_attention::EdgeGraph;
use ndarray::{Array2, ArrayView2};

use mmdegat::autodiff::checks::Gen;
use mmdegat::autodiff::{Indices, Tape, Tensor};

fn f32s(t: Tensor<f64>) -> Tensor<f32> {
    t.mapv(|v| v as f32)
}

fn matmul(c: &mut Criterion) {
    let mut g = Gen::new(1);
    for (name, m, k, n) in [("matmul 256x256x256", 256, 256, 256), ("matmul 64x2048x256", 64, 2048, 256)] {
        let a = f32s(g.uniform(&[m, k], -1.0, 1.0));
        let b = f32s(g.uniform(&[k, n], -1.0, 1.0));
        let mut tape = Tape::<f32>::new();
        c.bench_function(&format!("{name} forward"), |bch| {
            bch.iter(|| {
                tape.reset();
                let (ai, bi) = (tape.constant(a.clone()), tape.constant(b.clone()));
                tape.matmul(ai, bi).unwrap()
            })
        });
        c.bench_function(&format!("{name} forward+backward"), |bch| {
            bch.iter(|| {
                tape.reset();
                let (ai, bi) = (tape.param(a.clone()), tape.param(b.clone()));
                let y = tape.matmul(ai, bi).unwrap();
                let s = tape.sum_all(y);
                tape.backward(s).unwrap();
            })
        });
    }
}

fn conv(c: &mut Criterion) {
    let mut g = Gen::new(2);
    let x = f32s(g.uniform(&[64, 2, 64, 64], 0.0, 1.0));
    let w = f32s(g.uniform(&[16, 2, 5, 5], -0.2, 0.2));
    let b = f32s(g.uniform(&[16], -0.1, 0.1));
    let mut group = c.benchmark_group("conv2d b64 2x64x64->16x32x32 k5s2p2");
    group.sample_size(20);
    let mut tape = Tape::<f32>::inference();
    group.bench_function("forward (inference)", |bch| {
        bch.iter(|| {
            tape.reset();
            let (xi, wi, bi) = (tape.constant(x.clone()), tape.constant(w.clone()), tape.constant(b.clone()));
            tape.conv2d(xi, wi, Some(bi), 2, 2).unwrap()
        })
    });
    let mut tape = Tape::<f32>::new();
    group.bench_function("forward+backward (weights)", |bch| {
        bch.iter(|| {
            tape.reset();
            let (xi, wi, bi) = (tape.constant(x.clone()), tape.param(w.clone()), tape.param(b.clone()));
            let y = tape.conv2d(xi, wi, Some(bi), 2, 2).unwrap();
            let s = tape.sum_all(y);
            tape.backward(s).unwrap();
        })
    });
    group.bench_function("forward+backward (weights and input)", |bch| {
        bch.iter(|| {
            tape.reset();
            let (xi, wi, bi) = (tape.param(x.clone()), tape.param(w.clone()), tape.param(b.clone()));
            let y = tape.conv2d(xi, wi, Some(bi), 2, 2).unwrap();
            let s = tape.sum_all(y);
            tape.backward(s).unwrap();
        })
    });
    group.finish();
}

fn segment_softmax(c: &mut Criterion) {
    // A batch-64 graph: 64 x 108 nodes, ~21k edges (incl. self-loops), 4 heads.
    let (nodes, edges, heads) = (64 * 108, 21_000, 4);
    let mut g = Gen::new(3);
    let idx: Indices = Arc::from((0..edges).map(|e| (e * 7919) % nodes).collect::<Vec<_>>());
    let x = f32s(g.uniform(&[edges, heads], -3.0, 3.0));
    let mut tape = Tape::<f32>::new();
    c.bench_function("segment_softmax 21k edges x 4 heads forward+backward", |bch| {
        bch.iter(|| {
            tape.reset();
            let xi = tape.param(x.clone());
            let y = tape.segment_softmax(xi, &idx, nodes).unwrap();
            let s = tape.sum_all(y);
            tape.backward(s).unwrap();
        })
    });
    let mut tape = Tape::<f32>::inference();
    c.bench_function("segment_softmax 21k edges x 4 heads forward", |bch| {
        bch.iter(|| {
            tape.reset();
            let xi = tape.constant(x.clone());
            tape.segment_softmax(xi, &idx, nodes).unwrap()
        })
    });
}

fn rowgemm_vs_matrixmultiply(c: &mut Criterion) {
    let mut g = Gen::new(4);
    let mut group = c.benchmark_group("forward product");
    // The FC layer at batch 1 and 64, a DEGAT projection (6912 nodes), layer 1's edge product.
    for (m, k, n) in [(1, 2048, 256), (64, 2048, 256), (6912, 64, 64), (21010, 20, 64)] {
        let a = f32s(g.uniform(&[m, k], -1.0, 1.0)).into_raw_vec_and_offset().0;
        let b = f32s(g.uniform(&[k, n], -1.0, 1.0)).into_raw_vec_and_offset().0;
        let mut out = vec![0.0f32; m * n];
        group.bench_function(format!("{m}x{k}x{n} rowgemm"), |bch| {
            bch.iter(|| mmdegat::autodiff::kernels::rowgemm::gemm_rows(&a, &b, &mut out, m, k, n))
        });
        let (av, bv) = (ArrayView2::from_shape((m, k), &a).unwrap(), ArrayView2::from_shape((k, n), &b).unwrap());
        let mut cv = Array2::<f32>::zeros((m, n));
        // The engine's previous path: matrixmultiply, split over the same threads.
        group.bench_function(format!("{m}x{k}x{n} matrixmultiply"), |bch| {
            bch.iter(|| mmdegat::autodiff::kernels::gemm::gemm(av, bv, 0.0, cv.view_mut()))
        });
    }
    group.finish();
}

fn edge_attention(c: &mut Criterion) {
    // A batch-64 graph: 64 graphs of 108 nodes, ~21k edges (a self-loop on every node, the rest
    // inside each graph, as in the model's disjoint unions), D = 64, 4 heads.
    let (graphs, size, extra, d, heads) = (64, 108, 14_000, 64, 4);
    let nodes = graphs * size;
    let mut g = Gen::new(5);
    let within = |e: usize, mul: usize| (e % graphs) * size + (e * mul + 13) % size;
    let src: Indices = Arc::from((0..nodes).chain((0..extra).map(|e| within(e, 7919))).collect::<Vec<_>>());
    let dst: Indices = Arc::from((0..nodes).chain((0..extra).map(|e| within(e, 104_729))).collect::<Vec<_>>());
    let edges = src.len();
    let zi = f32s(g.uniform(&[nodes, d], -1.0, 1.0));
    let zj = f32s(g.uniform(&[nodes, d], -1.0, 1.0));
    let e = f32s(g.uniform(&[edges, 3], -1.0, 1.0));
    let we = f32s(g.uniform(&[3, d], -1.0, 1.0));
    let a = f32s(g.uniform(&[heads, d / heads], -0.3, 0.3));
    let mut group = c.benchmark_group("edge_attention 6912 nodes 21k edges D64 H4");
    // Inputs are bound once and the tape truncated back to them, as a model does with its
    // parameters, so the timing is the op's and not that of copying 3.5 MB of inputs.
    let inputs = [zi, zj, e, we, a];
    let mut tape = Tape::<f32>::inference();
    let v = inputs.clone().map(|t| tape.constant(t));
    group.bench_function("forward", |bch| {
        bch.iter(|| {
            tape.truncate(5);
            tape.edge_attention([v[0], v[1], v[2], v[3], v[4]], EdgeGraph::new(&src, &dst, nodes), 0.2).unwrap()
        })
    });
    let mut tape = Tape::<f32>::new();
    let v = inputs.map(|t| tape.param(t));
    group.bench_function("forward+backward", |bch| {
        bch.iter(|| {
            tape.truncate(5);
            let (agg, _) =
                tape.edge_attention([v[0], v[1], v[2], v[3], v[4]], EdgeGraph::new(&src, &dst, nodes), 0.2).unwrap();
            let s = tape.sum_all(agg);
            tape.backward(s).unwrap();
        })
    });
    group.finish();
}

criterion_group!(benches, matmul, conv, segment_softmax, rowgemm_vs_matrixmultiply, edge_attention);
criterion_main!(benches);
