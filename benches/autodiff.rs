//! Criterion benches of the autodiff engine's hot ops at the sizes MM-DEGAT uses:
//! matmul 256x256 and 64x2048x256 (the image encoder's FC layer at batch 64), conv2d forward and
//! backward on the spec's first layer (batch 64, 2x64x64 -> 16x32x32, k5 s2 p2), and segment
//! softmax over 21k edges x 4 heads (a batch-64 graph's attention).
//!
//! Run: `cargo bench --bench autodiff`.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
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

criterion_group!(benches, matmul, conv, segment_softmax);
criterion_main!(benches);
