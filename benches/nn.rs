//! Criterion benches of the network layers at the spec's sizes (forward + backward at batch 64,
//! the synthetic workload of `mmdegat bench`) and of one whole-model train step per model at
//! batch 15 (forward, backward, clipping, Adam).
//!
//! Run: `cargo bench --bench nn`.

use std::time::Duration;

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion};
use mmdegat::autodiff::{Tape, Var};
use mmdegat::nn::attention::{AttentionConfig, CrossAttention};
use mmdegat::nn::conv::{CnnConfig, CnnEncoder};
use mmdegat::nn::degat::{DegatLayer, Edges};
use mmdegat::nn::fusion::{GateInit, GatedFusion};
use mmdegat::nn::gcn::GcnEncoder;
use mmdegat::nn::heads::MlpHead;
use mmdegat::nn::init::Init;
use mmdegat::nn::pool::AttnPool;
use mmdegat::nn::synthetic::{bench_loss, workload, Scene, Workload};
use mmdegat::nn::{clip_grad_norm, ActorCritic, Adam, ModelConfig, ModelKind, ParamStore};

/// Times `f` (which records a forward pass on the tape and returns its output) plus a backward
/// of the output's sum, on a tape that keeps the bound parameters.
fn fwd_bwd(
    c: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    store: &ParamStore<f32>,
    f: impl Fn(&mut Tape<f32>, &mmdegat::nn::Bound) -> Var,
) {
    let mut tape = Tape::new();
    let p = store.bind(&mut tape);
    c.bench_function(name, |b| {
        b.iter(|| {
            tape.truncate(p.len());
            let y = f(&mut tape, &p);
            let s = tape.sum_all(y);
            tape.backward(s).expect("backward");
        })
    });
}

fn layers(c: &mut Criterion) {
    let w: Workload<f32> = workload(&Scene::SPEC, 64, 64, 0).expect("workload");
    let g = &w.obs.graphs;
    let edges = Edges { src: &g.src, dst: &g.dst, num_nodes: g.num_nodes() };
    let init = &mut Init::new(1);
    let mut group = c.benchmark_group("layers b64 fwd+bwd");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    let c = &mut group;

    let mut s = ParamStore::new();
    let cnn = CnnEncoder::new(&mut s, init, "cnn", CnnConfig::SPEC).expect("cnn");
    fwd_bwd(c, "cnn encoder", &s, |t, p| {
        let img = t.constant(w.obs.images.data.clone());
        cnn.forward(t, p, img).expect("cnn").feature
    });

    for (name, d_in) in [("degat layer 8->64", 8), ("degat layer 64->64", 64)] {
        let mut s = ParamStore::new();
        let l = DegatLayer::new(&mut s, init, "d", d_in, 3, 64, 4).expect("degat");
        let x = mmdegat::autodiff::Tensor::from_elem(vec![g.num_nodes(), d_in], 0.1f32);
        fwd_bwd(c, name, &s, |t, p| {
            let (h, e) = (t.param(x.clone()), t.constant(g.edge_features.clone()));
            l.forward(t, p, h, e, edges).expect("degat").h
        });
    }

    let mut s = ParamStore::new();
    let gcn = GcnEncoder::new(&mut s, init, "gcn", 8, 64).expect("gcn");
    fwd_bwd(c, "gcn encoder (2 layers)", &s, |t, p| {
        let x = t.param(g.node_features.clone());
        gcn.forward(t, p, x, edges).expect("gcn")
    });

    let h = mmdegat::autodiff::Tensor::from_elem(vec![g.num_nodes(), 64], 0.1f32);
    let mut s = ParamStore::new();
    let pool = AttnPool::new(&mut s, init, "pool", 64).expect("pool");
    fwd_bwd(c, "attention pooling", &s, |t, p| {
        let hv = t.param(h.clone());
        pool.forward(t, p, hv, &g.node_graph, 64).expect("pool").pooled
    });

    let f = mmdegat::autodiff::Tensor::from_elem(vec![64, 256], 0.1f32);
    for (name, t_len, kdim) in
        [("cross-attention 64 image tokens x32", 64, 32), ("cross-attention 108 nodes x64", 108, 64)]
    {
        let mut s = ParamStore::new();
        let att = CrossAttention::new(&mut s, init, "x", AttentionConfig::new(256, kdim, 256, 4)).expect("attention");
        let tok = mmdegat::autodiff::Tensor::from_elem(vec![64, t_len, kdim], 0.1f32);
        fwd_bwd(c, name, &s, |t, p| {
            let (q, k) = (t.param(f.clone()), t.param(tok.clone()));
            att.forward(t, p, q, k).expect("attention").out
        });
    }

    let mut s = ParamStore::new();
    let fu = GatedFusion::new(&mut s, init, "fuse", 256, GateInit::Random).expect("fusion");
    let head = MlpHead::new(&mut s, init, "actor", 256, 256, 8, 0.01).expect("head");
    fwd_bwd(c, "gated fusion + actor head", &s, |t, p| {
        let v: Vec<Var> = (0..4).map(|_| t.param(f.clone())).collect();
        let fused = fu.forward(t, p, v[0], v[1], v[2], v[3]).expect("fusion").fused;
        head.forward(t, p, fused).expect("head")
    });
    group.finish();
}

fn train_steps(c: &mut Criterion) {
    let w: Workload<f32> = workload(&Scene::SPEC, 64, 15, 0).expect("workload");
    let mut group = c.benchmark_group("train step b15");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    for kind in ModelKind::ALL {
        let mut model = ActorCritic::<f32>::new(ModelConfig::reference(kind), 0).expect("model");
        let mut adam = Adam::new(model.params(), 1e-4);
        let mut tape = Tape::new();
        let p = model.bind(&mut tape);
        group.bench_function(kind.name(), |b| {
            b.iter(|| {
                tape.truncate(p.len());
                let l = bench_loss(&model, &mut tape, &p, &w).expect("loss");
                tape.backward(l).expect("backward");
                let mut grads = p.grads(&tape);
                clip_grad_norm(&mut grads, 250.0);
                adam.step(model.params_mut(), &grads).expect("step");
                p.load(&mut tape, model.params()).expect("load");
            })
        });
    }
    group.finish();
}

criterion_group!(benches, layers, train_steps);
criterion_main!(benches);
