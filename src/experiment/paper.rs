//! The paper's reported numbers (Tables III and IV, Section V-B), as data: shown beside ours in
//! reports, never mixed with them.

/// A training budget, in the terms Table II states it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainingBudget {
    /// Episodes per actor.
    pub episodes: usize,
    /// Parallel environments (actors).
    pub actors: usize,
    /// Episode length T_max, slots (Table I).
    pub episode_slots: usize,
    /// Width of the networks' fused features (the spec's `d_model`).
    pub d_model: usize,
}

/// Table II's budget: the `paper` preset trains with it, and a report flags runs below it.
pub const TABLE_II: TrainingBudget = TrainingBudget { episodes: 2500, actors: 15, episode_slots: 500, d_model: 256 };

/// One row of the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRow {
    /// UAVs K.
    pub num_uavs: usize,
    /// Users N.
    pub num_users: usize,
    /// Method name as the CLI spells it (`mm-degat`, ..., `greedy`).
    pub method: &'static str,
    /// Jain's fairness.
    pub fairness: f64,
    /// Normalised efficiency.
    pub efficiency: f64,
    /// Composite score.
    pub composite: f64,
    /// Which table it is from.
    pub table: &'static str,
}

const fn row(
    table: &'static str,
    k: usize,
    n: usize,
    method: &'static str,
    fairness: f64,
    efficiency: f64,
    composite: f64,
) -> PaperRow {
    PaperRow { num_uavs: k, num_users: n, method, fairness, efficiency, composite, table }
}

/// Every row of Tables III (100 users; 3 and 5 UAVs) and IV (4 UAVs; 100 and 150 users).
pub const PAPER_ROWS: [PaperRow; 20] = [
    row("III", 3, 100, "mm-degat", 0.840, 0.5035, 0.672),
    row("III", 3, 100, "degat-ppo", 0.792, 0.4892, 0.641),
    row("III", 3, 100, "cnn-ppo", 0.599, 0.5439, 0.571),
    row("III", 3, 100, "gcn-ppo", 0.259, 0.3757, 0.317),
    row("III", 3, 100, "greedy", 0.188, 0.2421, 0.215),
    row("III", 5, 100, "mm-degat", 0.907, 0.4925, 0.700),
    row("III", 5, 100, "degat-ppo", 0.884, 0.4545, 0.669),
    row("III", 5, 100, "cnn-ppo", 0.892, 0.5031, 0.698),
    row("III", 5, 100, "gcn-ppo", 0.371, 0.3135, 0.342),
    row("III", 5, 100, "greedy", 0.192, 0.1500, 0.171),
    row("IV", 4, 100, "mm-degat", 0.912, 0.4911, 0.702),
    row("IV", 4, 100, "degat-ppo", 0.780, 0.4726, 0.626),
    row("IV", 4, 100, "cnn-ppo", 0.849, 0.4857, 0.667),
    row("IV", 4, 100, "gcn-ppo", 0.224, 0.2355, 0.230),
    row("IV", 4, 100, "greedy", 0.190, 0.1846, 0.187),
    row("IV", 4, 150, "mm-degat", 0.867, 0.5403, 0.704),
    row("IV", 4, 150, "degat-ppo", 0.714, 0.5210, 0.618),
    row("IV", 4, 150, "cnn-ppo", 0.828, 0.5095, 0.669),
    row("IV", 4, 150, "gcn-ppo", 0.246, 0.4068, 0.326),
    row("IV", 4, 150, "greedy", 0.206, 0.2842, 0.245),
];

/// The paper's row for `method` with K UAVs and N users, if it reports one.
pub fn lookup(num_uavs: usize, num_users: usize, method: &str) -> Option<&'static PaperRow> {
    PAPER_ROWS.iter().find(|r| r.num_uavs == num_uavs && r.num_users == num_users && r.method == method)
}
