//! Criterion benchmarks of the simulator: a full `Env::step` (physics and both observations) for
//! K = 4 with N = 100 and N = 150, the association alone, and the image rendering alone.

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use mmdegat::env::association::{Associator, Link};
use mmdegat::env::observation::{Image, ObservationBuilder};
use mmdegat::env::{Env, Greedy, Policy, Preset, RandomPolicy};

/// A mid-episode state: 50 Greedy slots from seed 1, so batteries, throughput and links are
/// non-trivial.
fn warmed_env(preset: Preset) -> Env {
    let mut env = Env::new(preset.config()).expect("presets are valid");
    let mut obs = env.reset(1);
    let mut greedy = Greedy::new();
    greedy.reset(&env);
    for _ in 0..50 {
        let a = greedy.act(&env, &obs);
        obs = env.step(&a).expect("valid action").obs;
    }
    env
}

fn bench_step(c: &mut Criterion) {
    for preset in [Preset::K4N100, Preset::K4N150] {
        let env = warmed_env(preset);
        let mut policy = RandomPolicy::new(7);
        let obs = env.observation();
        let actions: Vec<Vec<f64>> = (0..64).map(|_| policy.act(&env, &obs)).collect();
        let mut i = 0;
        c.bench_function(&format!("env_step_{}", preset.name()), |b| {
            b.iter_batched_ref(
                || env.clone(),
                |e| {
                    i = (i + 1) % actions.len();
                    black_box(e.step(&actions[i]).expect("valid action"))
                },
                BatchSize::SmallInput,
            )
        });
    }
}

fn bench_association(c: &mut Criterion) {
    for preset in [Preset::K4N100, Preset::K4N150] {
        let env = warmed_env(preset);
        let cfg = env.config();
        let mut associator = Associator::new(cfg.uav_altitude_m, cfg.coverage_radius_m, cfg.num_subchannels);
        let active = vec![true; cfg.num_uavs];
        let mut links: Vec<Link> = Vec::new();
        c.bench_function(&format!("association_{}", preset.name()), |b| {
            b.iter(|| {
                associator.associate(
                    black_box(env.uav_positions()),
                    &active,
                    &env.scenario().users,
                    env.channel(),
                    &mut links,
                );
                black_box(links.len())
            })
        });
    }
}

fn bench_image(c: &mut Criterion) {
    for preset in [Preset::K4N100, Preset::K4N150] {
        let env = warmed_env(preset);
        let builder = ObservationBuilder::new(env.config(), &env.scenario().users);
        let mut image = Image::zeros(env.config().image_cells);
        c.bench_function(&format!("image_{}", preset.name()), |b| {
            b.iter(|| {
                builder.render_image(black_box(&env.obs_state()), &mut image);
                black_box(image.data[0])
            })
        });
    }
}

criterion_group!(benches, bench_step, bench_association, bench_image);
criterion_main!(benches);
