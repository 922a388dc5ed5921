//! Criterion bench of one PPO update (3 epochs, minibatches of 64) of MM-DEGAT at the spec's
//! sizes on a 960-sample buffer: 15 actors x 64 steps of the default scenario (K = 4, N = 100).
//! The rollout is collected once, outside the timed region; every sample learns on a clone of it.
//!
//! Run: `cargo bench --bench ppo`.

use criterion::{criterion_group, criterion_main, Criterion};
use mmdegat::env::ScenarioConfig;
use mmdegat::nn::{ModelConfig, ModelKind};
use mmdegat::rl::{PpoConfig, TrainConfig, Trainer};

fn ppo_update(c: &mut Criterion) {
    let scenario = ScenarioConfig { episode_slots: 64, ..Default::default() };
    let cfg = TrainConfig {
        scenario,
        model: ModelConfig::reference(ModelKind::MmDegat),
        ppo: PpoConfig::default(),
        seed: 0,
        episodes: 1_000,
        fixed_scenario_seed: None,
        variant: None,
    };
    let mut trainer = Trainer::new(cfg).expect("valid config");
    let experience = trainer.collect().expect("rollout");
    assert_eq!(experience.len(), 960);
    let mut group = c.benchmark_group("ppo");
    group.sample_size(10);
    group.bench_function("update mm-degat 960 samples (15 actors x 64), 3 epochs", |b| {
        b.iter(|| trainer.learn(experience.clone()).expect("update"))
    });
    group.finish();
}

criterion_group!(benches, ppo_update);
criterion_main!(benches);
