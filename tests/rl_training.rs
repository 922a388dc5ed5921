//! End-to-end tests of the actor-learner on small configs: learning, reproducibility across
//! runs and thread counts, and bit-identical resume.

use mmdegat::env::ScenarioConfig;
use mmdegat::nn::conv::CnnConfig;
use mmdegat::nn::{ActorHeadKind, CriticHeadKind, GateGradient, GateInit, ModelConfig, ModelKind};
use mmdegat::rl::{DistMode, PpoConfig, TrainConfig, Trainer, UpdateReport};

/// A small network of `kind` for `uavs` UAVs on 16x16 images.
fn small_model(kind: ModelKind, uavs: usize) -> ModelConfig {
    ModelConfig {
        kind,
        num_uavs: uavs,
        node_dim: 8,
        edge_dim: 3,
        graph_hidden: 8,
        graph_heads: 2,
        d_model: 16,
        attn_heads: 2,
        head_hidden: 16,
        cnn: CnnConfig { in_channels: 2, image_size: 16, channels: [4, 4, 4], out_dim: 16 },
        actor_head: ActorHeadKind::PerUav,
        bounded_mean: true,
        uav_identity: true,
        critic_head: CriticHeadKind::Team,
        gate_init: GateInit::Random,
        gate_gradient: GateGradient::All,
    }
}

/// 2 UAVs, 10 users, 8-slot episodes, 3 actors.
fn tiny(kind: ModelKind, mode: DistMode) -> TrainConfig {
    let scenario =
        ScenarioConfig { num_uavs: 2, num_users: 10, episode_slots: 8, image_cells: 16, ..Default::default() };
    let ppo = PpoConfig { actors: 3, minibatch_size: 4, epochs: 2, mode, ..Default::default() };
    TrainConfig {
        scenario,
        model: small_model(kind, 2),
        ppo,
        seed: 11,
        episodes: 3,
        fixed_scenario_seed: None,
        variant: None,
    }
}

fn run(cfg: &TrainConfig, threads: usize, updates: usize) -> (String, Vec<UpdateReport>) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let mut t = Trainer::new(cfg.clone()).unwrap();
        let reports: Vec<UpdateReport> = (0..updates).map(|_| t.update().unwrap()).collect();
        (serde_json::to_string(&t.state().unwrap()).unwrap(), reports)
    })
}

/// Three updates of `cfg` with a checkpoint taken after the first and resumed from its JSON:
/// the final state and the three reports.
fn resumed_after_one_update(cfg: &TrainConfig) -> (String, Vec<UpdateReport>) {
    let mut t = Trainer::new(cfg.clone()).unwrap();
    let mut log = vec![t.update().unwrap()];
    let saved = serde_json::to_string(&t.state().unwrap()).unwrap();
    drop(t);
    let mut t = Trainer::resume(serde_json::from_str(&saved).unwrap()).unwrap();
    log.push(t.update().unwrap());
    log.push(t.update().unwrap());
    (serde_json::to_string(&t.state().unwrap()).unwrap(), log)
}

#[test]
fn every_model_trains_in_both_modes_and_is_bit_reproducible_across_thread_counts() {
    for kind in ModelKind::ALL {
        for mode in [DistMode::Sync, DistMode::Paper] {
            let cfg = tiny(kind, mode);
            let (state1, log1) = run(&cfg, 1, 2);
            let (state2, log2) = run(&cfg, 2, 2);
            assert_eq!(log1, log2, "{kind} {mode:?}: metrics differ between 1 and 2 threads");
            assert!(state1 == state2, "{kind} {mode:?}: checkpoints differ between 1 and 2 threads");
            let (state3, _) = run(&cfg, 2, 2);
            assert!(state2 == state3, "{kind} {mode:?}: two runs differ");
            assert_eq!(log1.len(), 2);
            assert!(log1.iter().all(|r| r.policy_loss.is_finite() && r.value_loss.is_finite()));
            assert_eq!(log1[0].episodes.len(), 3, "each actor finished one 8-slot episode");
            assert_eq!(log1[1].gate.is_some(), kind == ModelKind::MmDegat);
            let mut other = cfg.clone();
            other.seed += 1;
            assert_ne!(run(&other, 2, 1).1[0], log1[0], "{kind} {mode:?}: the seed changes nothing");
        }
    }
}

#[test]
fn the_first_minibatch_of_an_update_has_ratio_exactly_one() {
    // One epoch of one minibatch per actor that covers its whole trajectory: the weights have not
    // moved when it is evaluated, and old log-probs come from the same tape code, so every
    // ratio is exactly 1 and the approximate KL exactly 0. The second epoch moves it.
    // The same holds for the per-UAV critic's ratios of each UAV's own action dimensions.
    for critic in [CriticHeadKind::Team, CriticHeadKind::PerUav] {
        let mut cfg = tiny(ModelKind::MmDegat, DistMode::Sync);
        cfg.model.critic_head = critic;
        cfg.ppo.minibatch_size = 8;
        cfg.ppo.epochs = 1;
        let mut t = Trainer::new(cfg.clone()).unwrap();
        let r = t.update().unwrap();
        assert_eq!(r.approx_kl, 0.0, "{critic:?}: ratio != 1 on the first minibatch");
        assert_eq!(r.clip_fraction, 0.0);
        cfg.ppo.epochs = 3;
        cfg.ppo.learning_rate = 1e-2;
        let r = Trainer::new(cfg).unwrap().update().unwrap();
        assert!(r.approx_kl > 0.0, "{critic:?}: later epochs see the updated policy");
    }
}

#[test]
fn resume_continues_bit_identically() {
    for mode in [DistMode::Sync, DistMode::Paper] {
        let cfg = tiny(ModelKind::MmDegat, mode);
        let (full, full_log) = run(&cfg, 2, 3);
        let (state, log) = resumed_after_one_update(&cfg);
        assert_eq!(log, full_log, "{mode:?}");
        assert!(state == full, "{mode:?}: final state differs");
    }
}

#[test]
fn invalid_training_configs_are_errors() {
    let mut cfg = tiny(ModelKind::CnnPpo, DistMode::Sync);
    cfg.model.num_uavs = 3;
    assert!(Trainer::new(cfg).is_err(), "model and scenario disagree on K");
    let mut cfg = tiny(ModelKind::CnnPpo, DistMode::Sync);
    cfg.ppo.rollout_steps = Some(3);
    assert!(Trainer::new(cfg).unwrap_err().to_string().contains("rollout_steps"));
    let mut cfg = tiny(ModelKind::CnnPpo, DistMode::Sync);
    cfg.scenario.image_cells = 32;
    assert!(Trainer::new(cfg).unwrap_err().to_string().contains("image_cells"));
    let mut cfg = tiny(ModelKind::CnnPpo, DistMode::Sync);
    cfg.ppo.epochs = 0;
    assert!(Trainer::new(cfg).unwrap_err().to_string().contains("epochs"));
}

/// One episode of `policy` on the fixed layout; returns the accumulated reward.
fn episode_return(cfg: &TrainConfig, policy: &mut dyn mmdegat::env::Policy) -> f64 {
    let mut env = mmdegat::env::Env::new(cfg.scenario.clone()).unwrap();
    let mut obs = env.reset(cfg.fixed_scenario_seed.unwrap());
    policy.reset(&env);
    let mut total = 0.0;
    loop {
        let a = policy.act(&env, &obs);
        let s = env.step(&a).unwrap();
        total += s.reward;
        obs = s.obs;
        if s.done {
            return total;
        }
    }
}

/// Flies at full speed toward the users' centroid, then hovers: close to optimal for one UAV
/// and one tight hotspot, and written independently of the trainer.
struct Oracle;

impl mmdegat::env::Policy for Oracle {
    fn name(&self) -> &str {
        "oracle"
    }
    fn reset(&mut self, _: &mmdegat::env::Env) {}
    fn act(&mut self, env: &mmdegat::env::Env, _: &mmdegat::env::Observation) -> Vec<f64> {
        let users = &env.scenario().users;
        let n = users.len() as f64;
        let c = users.iter().fold([0.0, 0.0], |a, u| [a[0] + u[0] / n, a[1] + u[1] / n]);
        let q = env.uav_positions()[0];
        let (dx, dy) = (c[0] - q[0], c[1] - q[1]);
        let step = env.config().max_speed_mps * env.config().movement_duration_s;
        let scale = ((dx * dx + dy * dy).sqrt() / step).max(1.0);
        vec![dx / step / scale, dy / step / scale]
    }
}

#[test]
fn ppo_learns_to_fly_one_uav_to_its_users() {
    // One UAV, 8 users in one tight hotspot 950 m away, 20-slot episodes on a fixed layout:
    // the UAV must learn to cross the area and stay over the users.
    let scenario = ScenarioConfig {
        num_uavs: 1,
        num_users: 8,
        episode_slots: 20,
        image_cells: 16,
        hotspot_count: 1,
        hotspot_fraction: 1.0,
        hotspot_sigma_m: 30.0,
        coverage_radius_m: 200.0,
        ..Default::default()
    };
    let mut model = small_model(ModelKind::GcnPpo, 1);
    (model.graph_hidden, model.d_model, model.head_hidden) = (16, 32, 32);
    let ppo = PpoConfig {
        actors: 4,
        minibatch_size: 20,
        epochs: 4,
        learning_rate: 3e-3,
        entropy_coef: 0.0,
        ..Default::default()
    };
    let cfg = TrainConfig { scenario, model, ppo, seed: 5, episodes: 60, fixed_scenario_seed: Some(7), variant: None };

    let oracle = episode_return(&cfg, &mut Oracle);
    let random: f64 = (0..5).map(|s| episode_return(&cfg, &mut mmdegat::env::RandomPolicy::new(s))).sum::<f64>() / 5.0;
    let mut trainer = Trainer::new(cfg.clone()).unwrap();
    let untrained = episode_return(&cfg, &mut mmdegat::rl::LearnedPolicy::new(trainer.model().clone()));
    let mut updates = 0;
    while !trainer.is_done() {
        trainer.update().unwrap();
        updates += 1;
    }
    let learned = episode_return(&cfg, &mut mmdegat::rl::LearnedPolicy::new(trainer.model().clone()));
    eprintln!("oracle {oracle:.2}, random {random:.2}, untrained {untrained:.2}, learned {learned:.2} after {updates} updates");
    assert!(oracle > 10.0, "the task has a high-return solution ({oracle:.2})");
    assert!(
        random < 0.2 * oracle && untrained < 0.2 * oracle,
        "random {random:.2} / untrained {untrained:.2} must not solve it"
    );
    assert!(
        learned >= 0.6 * oracle,
        "after {updates} updates PPO reaches {learned:.2}, below 60% of the oracle's {oracle:.2} (random {random:.2})"
    );
}

#[test]
fn asynchronous_paper_mode_trains() {
    // U = 2 of 3 actors: the learner steps after every second gradient (and once more for the
    // remainder at the end of the round). Timing-dependent, so only sanity is checked.
    let mut cfg = tiny(ModelKind::DegatPpo, DistMode::Paper);
    cfg.ppo.update_threshold = Some(2);
    let before = serde_json::to_value(Trainer::new(cfg.clone()).unwrap().state().unwrap().network).unwrap();
    let mut t = Trainer::new(cfg).unwrap();
    for _ in 0..2 {
        let r = t.update().unwrap();
        assert!(r.policy_loss.is_finite() && r.grad_norm.is_finite() && r.grad_norm > 0.0);
        assert_eq!(r.episodes.len(), 3);
    }
    let after = serde_json::to_value(t.state().unwrap().network).unwrap();
    assert_ne!(before, after, "the learner applied the actors' gradients");
}

#[test]
fn optional_features_stay_reproducible_and_resume_exactly() {
    let mut cfg = tiny(ModelKind::MmDegat, DistMode::Sync);
    cfg.ppo.normalize_obs = true;
    cfg.ppo.normalize_reward = true;
    cfg.ppo.clip_value = true;
    cfg.ppo.anneal_lr = true;
    cfg.ppo.learning_rate = 1e-2;
    cfg.ppo.epochs = 4;
    cfg.ppo.target_kl = Some(1e-4);
    let (full1, log1) = run(&cfg, 1, 3);
    let (full2, log2) = run(&cfg, 2, 3);
    assert_eq!(log1, log2);
    assert!(full1 == full2);
    assert!(log1[1].learning_rate < log1[0].learning_rate, "annealed");
    assert!(log1.iter().any(|r| r.epochs_run < cfg.ppo.epochs), "a tiny target KL stops an update early");
    let state: mmdegat::rl::TrainState = serde_json::from_str(&full1).unwrap();
    assert!(state.obs_norm.as_ref().is_some_and(|s| s.count > 0.0), "node-feature statistics are kept");
    assert!(state.reward_scalers.as_ref().is_some_and(|s| s.len() == 3));
    let (state, log) = resumed_after_one_update(&cfg);
    assert_eq!(log, log1);
    assert!(state == full1);
}

#[test]
fn the_per_uav_critic_trains_every_model_reproducibly_and_resumes_exactly() {
    for kind in ModelKind::ALL {
        let mut cfg = tiny(kind, DistMode::Sync);
        cfg.model.critic_head = CriticHeadKind::PerUav;
        cfg.ppo.normalize_reward = true;
        let (full1, log1) = run(&cfg, 1, 3);
        let (full2, log2) = run(&cfg, 2, 3);
        assert_eq!(log1, log2, "{kind}: metrics differ between 1 and 2 threads");
        assert!(full1 == full2, "{kind}: checkpoints differ between 1 and 2 threads");
        assert!(log1.iter().all(|r| r.policy_loss.is_finite() && r.value_loss.is_finite()));
        // One return per UAV: each actor's scaler tracks K = 2 streams.
        let state: mmdegat::rl::TrainState = serde_json::from_str(&full1).unwrap();
        assert!(state.reward_scalers.as_ref().is_some_and(|s| s.iter().all(|r| r.returns.len() == 2)));
        // The team critic on the same seed learns from other rewards: another run.
        let mut team = cfg.clone();
        team.model.critic_head = CriticHeadKind::Team;
        assert_ne!(run(&team, 2, 1).1[0], log1[0], "{kind}: the critic head changes nothing");
        let (state, log) = resumed_after_one_update(&cfg);
        assert_eq!(log, log1, "{kind}: resumed run differs");
        assert!(state == full1, "{kind}: final state differs");
    }
}

#[test]
fn a_scheduled_log_std_decays_linearly_in_both_modes_and_is_not_learned() {
    // 3 episodes of 8 slots in 4-slot segments: 6 updates, from log-std 0 to -1 in steps of 0.2.
    for mode in [DistMode::Sync, DistMode::Paper] {
        let mut cfg = tiny(ModelKind::MmDegat, mode);
        cfg.ppo.rollout_steps = Some(4);
        cfg.ppo.final_log_std = Some(-1.0);
        cfg.ppo.learning_rate = 1e-2;
        let mut t = Trainer::new(cfg.clone()).unwrap();
        assert_eq!(t.total_updates(), 6);
        let log_std = |t: &Trainer| {
            let id = t.model().params().id("actor.log_std").unwrap();
            t.model().params().get(id).iter().map(|&v| v as f64).collect::<Vec<_>>()
        };
        for u in 0..6 {
            t.update().unwrap();
            // The update's Adam steps left the value the schedule set for it.
            let want = -(u as f64) / 5.0;
            assert!(log_std(&t).iter().all(|&v| (v - want).abs() < 1e-6), "{mode:?} update {u}: {:?}", log_std(&t));
        }
        // Without the schedule the same run learns its log-std.
        cfg.ppo.final_log_std = None;
        let mut learned = Trainer::new(cfg).unwrap();
        learned.update().unwrap();
        assert!(log_std(&learned).iter().any(|&v| v != 0.0), "{mode:?}: the log-std was not learned");
    }
}

#[test]
fn a_log_std_decay_fraction_reaches_the_final_value_early_and_holds_it() {
    // 6 updates (u = 0..5); decaying over 0.4 of the run reaches -1 at update 0.4 * 5 = 2:
    // 0, -0.5, -1, then -1 held while the (annealed) learning rate is still above 0.
    let mut cfg = tiny(ModelKind::DegatPpo, DistMode::Sync);
    cfg.ppo.rollout_steps = Some(4);
    cfg.ppo.final_log_std = Some(-1.0);
    cfg.ppo.log_std_decay_fraction = 0.4;
    cfg.ppo.anneal_lr = true;
    let mut t = Trainer::new(cfg).unwrap();
    assert_eq!(t.total_updates(), 6);
    let id = t.model().params().id("actor.log_std").unwrap();
    for (u, want) in [0.0, -0.5, -1.0, -1.0, -1.0, -1.0].into_iter().enumerate() {
        let report = t.update().unwrap();
        let got = t.model().params().get(id).iter().map(|&v| v as f64).collect::<Vec<_>>();
        assert!(got.iter().all(|&v| (v - want).abs() < 1e-6), "update {u}: {got:?}, want {want}");
        assert!(report.learning_rate > 0.0, "update {u}: the learning rate is annealed to 0 only after the run");
    }
}
