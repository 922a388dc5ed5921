//! User association under constraints (5)-(7): greedy by SNR with backfilling (Section III-C,
//! docs/PARAMETERS.md "Association").
//!
//! All in-range (UAV, user) pairs are ranked by SNR, best first, and walked once; a pair is assigned
//! when its user is still unserved and its UAV still has a free subchannel. A user whose best UAV is
//! full is thereby backfilled to its next-best in-range UAV. Ties break by (UAV index, user index).
//!
//! Because every UAV flies at the same altitude, SNR is a strictly decreasing function of the
//! horizontal distance alone (tested in [`crate::env::channel`]), so ranking by squared distance,
//! ascending, is the same ranking as by SNR, descending, and equal distances are exactly equal SNRs.
//! The channel is then evaluated only for the at most K N_s assigned pairs.

use super::channel::Channel;

/// One assignment x_{k,j,m} = 1: UAV `uav` serves user `user` on subchannel `subchannel`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Link {
    /// UAV index k.
    pub uav: usize,
    /// Subchannel index m of that UAV, 0-based, in order of assignment.
    pub subchannel: usize,
    /// User index j.
    pub user: usize,
    /// SNR omega of eq. (3), linear.
    pub snr: f64,
    /// Rate R of eq. (4), bit/s.
    pub rate_bps: f64,
}

/// The association rule of one scenario, with reusable buffers so that a step allocates nothing.
#[derive(Debug, Clone)]
pub struct Associator {
    altitude_m: f64,
    coverage_radius_m: f64,
    num_subchannels: usize,
    /// In-range candidate pairs: (squared horizontal distance, UAV, user).
    candidates: Vec<(f64, u32, u32)>,
    served: Vec<bool>,
    used: Vec<usize>,
}

impl Associator {
    /// An associator for UAVs at `altitude_m` with coverage range `coverage_radius_m` (m) and
    /// `num_subchannels` subchannels each.
    pub fn new(altitude_m: f64, coverage_radius_m: f64, num_subchannels: usize) -> Self {
        Self {
            altitude_m,
            coverage_radius_m,
            num_subchannels,
            candidates: Vec::new(),
            served: Vec::new(),
            used: Vec::new(),
        }
    }

    /// Computes the association of one slot into `links` (cleared first), eqs. (5)-(7).
    ///
    /// `uavs` are UAV positions, `active[k]` says whether UAV k may serve (false while charging or
    /// grounded), `users` are user positions (m). A pair is in range when the 3-D distance is at
    /// most R_cov (eq. 7): d_h^2 + h^2 <= R_cov^2. Links come out in assignment order (best first).
    pub fn associate(
        &mut self,
        uavs: &[[f64; 2]],
        active: &[bool],
        users: &[[f64; 2]],
        channel: &Channel,
        links: &mut Vec<Link>,
    ) {
        let (altitude_m, coverage_radius_m) = (self.altitude_m, self.coverage_radius_m);
        let num_subchannels = self.num_subchannels;
        links.clear();
        self.candidates.clear();
        let max_sq = coverage_radius_m * coverage_radius_m - altitude_m * altitude_m;
        for (k, (q, &on)) in uavs.iter().zip(active).enumerate() {
            if !on || num_subchannels == 0 {
                continue;
            }
            for (j, p) in users.iter().enumerate() {
                let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                let d_sq = dx * dx + dy * dy;
                if d_sq <= max_sq {
                    self.candidates.push((d_sq, k as u32, j as u32));
                }
            }
        }
        // (distance, UAV, user) is unique per pair, so an unstable sort is deterministic.
        self.candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        self.served.clear();
        self.served.resize(users.len(), false);
        self.used.clear();
        self.used.resize(uavs.len(), 0);
        let capacity = active.iter().filter(|&&a| a).count() * num_subchannels;
        for &(d_sq, k, j) in &self.candidates {
            if links.len() == capacity {
                break;
            }
            let (k, j) = (k as usize, j as usize);
            if self.served[j] || self.used[k] == num_subchannels {
                continue;
            }
            let snr = channel.snr(d_sq.sqrt());
            links.push(Link { uav: k, subchannel: self.used[k], user: j, snr, rate_bps: channel.rate_bps(snr) });
            self.served[j] = true;
            self.used[k] += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::config::ScenarioConfig;
    use proptest::prelude::*;

    const H: f64 = 100.0;
    const R: f64 = 350.0;

    fn point() -> impl Strategy<Value = [f64; 2]> {
        (0.0f64..1000.0, 0.0f64..1000.0).prop_map(|(x, y)| [x, y])
    }

    fn d3(a: [f64; 2], b: [f64; 2]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + H * H).sqrt()
    }

    fn run(uavs: &[[f64; 2]], active: &[bool], users: &[[f64; 2]], ns: usize) -> Vec<Link> {
        let ch = Channel::new(&ScenarioConfig::default());
        let mut links = Vec::new();
        Associator::new(H, R, ns).associate(uavs, active, users, &ch, &mut links);
        links
    }

    /// The specification read literally: evaluate the SNR of every in-range pair and rank by it.
    fn by_snr(uavs: &[[f64; 2]], active: &[bool], users: &[[f64; 2]], ns: usize) -> Vec<(usize, usize)> {
        let ch = Channel::new(&ScenarioConfig::default());
        let mut pairs = Vec::new();
        for (k, q) in uavs.iter().enumerate() {
            for (j, p) in users.iter().enumerate() {
                if active[k] && d3(*q, *p) <= R {
                    let dh = (q[0] - p[0]).hypot(q[1] - p[1]);
                    pairs.push((ch.snr(dh), k, j));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut served = vec![false; users.len()];
        let mut used = vec![0; uavs.len()];
        let mut out = Vec::new();
        for (_, k, j) in pairs {
            if !served[j] && used[k] < ns {
                served[j] = true;
                used[k] += 1;
                out.push((k, j));
            }
        }
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn constraints_5_6_7_and_backfilling_hold(
            uavs in prop::collection::vec(point(), 1..6),
            active_bits in prop::collection::vec(any::<bool>(), 6),
            users in prop::collection::vec(point(), 0..160),
            ns in 1usize..12,
        ) {
            let active = &active_bits[..uavs.len()];
            let links = run(&uavs, active, &users, ns);
            let mut per_user = vec![0usize; users.len()];
            let mut per_sub = vec![vec![0usize; ns]; uavs.len()];
            for l in &links {
                per_user[l.user] += 1;
                prop_assert!(l.subchannel < ns);
                per_sub[l.uav][l.subchannel] += 1;
                // (7): within R_cov in 3-D; charging/grounded UAVs serve no one.
                prop_assert!(d3(uavs[l.uav], users[l.user]) <= R + 1e-9);
                prop_assert!(active[l.uav]);
                prop_assert!(l.rate_bps > 0.0);
            }
            // (5) and (6).
            prop_assert!(per_user.iter().all(|&c| c <= 1));
            prop_assert!(per_sub.iter().flatten().all(|&c| c <= 1));
            // Backfilling: no unserved in-range user while that UAV has a free subchannel.
            for (k, q) in uavs.iter().enumerate() {
                let used = per_sub[k].iter().sum::<usize>();
                if !active[k] || used == ns {
                    continue;
                }
                for (j, p) in users.iter().enumerate() {
                    prop_assert!(
                        per_user[j] == 1 || d3(*q, *p) > R,
                        "user {} in range of UAV {} with a free subchannel is unserved", j, k
                    );
                }
            }
        }

        #[test]
        fn distance_ranking_equals_snr_ranking(
            uavs in prop::collection::vec(point(), 1..6),
            users in prop::collection::vec(point(), 0..120),
            ns in 1usize..12,
        ) {
            let active = vec![true; uavs.len()];
            let got: Vec<(usize, usize)> =
                run(&uavs, &active, &users, ns).iter().map(|l| (l.uav, l.user)).collect();
            prop_assert_eq!(got, by_snr(&uavs, &active, &users, ns));
        }
    }

    #[test]
    fn full_uav_backfills_to_next_best() {
        // Two users right under UAV 0 (one subchannel); UAV 1 is farther but in range of both.
        let uavs = [[500.0, 500.0], [700.0, 500.0]];
        let users = [[500.0, 500.0], [510.0, 500.0]];
        let links = run(&uavs, &[true, true], &users, 1);
        let pairs: Vec<(usize, usize)> = links.iter().map(|l| (l.uav, l.user)).collect();
        assert_eq!(pairs, vec![(0, 0), (1, 1)]);
    }
}
