//! Random observations of the spec's shapes: the benchmark workload, built exactly as
//! `random_graph` in the PyTorch reference (`bench/torch_reference.py`), from a seeded
//! `ChaCha8Rng`.
//!
//! Per graph: K UAVs, N users, M stations at positions uniform in a 1000 m square; node
//! features `[type one-hot (3), x/L, y/L, three uniform numbers]`; UAV-user edges both ways
//! within 350 m, UAV-station edges both ways within 80 m, a self-loop on every node; edge
//! features `[dx/L, dy/L, d/L]` of `pos[dst] - pos[src]`. Images are uniform in `[0, 1)`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::autodiff::{Real, Tape, Tensor, Var};

use super::batch::{Graph, GraphBatch, ImageBatch, ObsBatch};
use super::error::Result;
use super::heads::gaussian_log_prob;
use super::init::gaussian;
use super::model::ActorCritic;
use super::params::Bound;

/// The scene sizes of a synthetic graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    /// UAVs (K).
    pub uavs: usize,
    /// Users (N).
    pub users: usize,
    /// Charging stations (M).
    pub stations: usize,
    /// Side of the square area, metres.
    pub area: f64,
    /// UAV-user link range, metres.
    pub coverage: f64,
    /// UAV-station link range, metres.
    pub charging: f64,
}

impl Scene {
    /// The benchmark scene: K = 4, N = 100, M = 4, 1000 m, 350 m, 80 m.
    pub const SPEC: Scene = Scene { uavs: 4, users: 100, stations: 4, area: 1000.0, coverage: 350.0, charging: 80.0 };

    /// Nodes per graph.
    pub fn nodes(&self) -> usize {
        self.uavs + self.users + self.stations
    }
}

/// One random graph of `scene` (module docs).
pub fn random_graph<T: Real>(scene: &Scene, rng: &mut ChaCha8Rng) -> Graph<T> {
    let (k, n) = (scene.uavs, scene.nodes());
    let pos: Vec<[f64; 2]> =
        (0..n).map(|_| [rng.random::<f64>() * scene.area, rng.random::<f64>() * scene.area]).collect();
    let mut x = Tensor::<T>::zeros(vec![n, 8]);
    for i in 0..n {
        let kind = if i < k {
            0
        } else if i < k + scene.users {
            1
        } else {
            2
        };
        x[[i, kind]] = T::one();
        x[[i, 3]] = T::c(pos[i][0] / scene.area);
        x[[i, 4]] = T::c(pos[i][1] / scene.area);
    }
    for i in 0..n {
        for c in 5..8 {
            x[[i, c]] = T::c(rng.random::<f64>());
        }
    }
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for u in 0..k {
        for j in k..n {
            let d = (pos[u][0] - pos[j][0]).hypot(pos[u][1] - pos[j][1]);
            let lim = if j < k + scene.users { scene.coverage } else { scene.charging };
            if d <= lim {
                src.extend([u, j]);
                dst.extend([j, u]);
            }
        }
    }
    src.extend(0..n);
    dst.extend(0..n);
    let mut e = Tensor::<T>::zeros(vec![src.len(), 3]);
    for (i, (&s, &d)) in src.iter().zip(&dst).enumerate() {
        let (dx, dy) = ((pos[d][0] - pos[s][0]) / scene.area, (pos[d][1] - pos[s][1]) / scene.area);
        e[[i, 0]] = T::c(dx);
        e[[i, 1]] = T::c(dy);
        e[[i, 2]] = T::c(dx.hypot(dy));
    }
    Graph { node_features: x, src, dst, edge_features: e }
}

/// A synthetic training batch: observations, actions and advantages.
#[derive(Debug, Clone)]
pub struct Workload<T: Real> {
    /// Images `[B, 2, 64, 64]` and graphs.
    pub obs: ObsBatch<T>,
    /// Standard normal actions `[B, 2K]`.
    pub action: Tensor<T>,
    /// Standard normal advantages `[B]`.
    pub advantage: Tensor<T>,
}

/// `batch` random states of `scene` with `image_size` images, from `seed`.
pub fn workload<T: Real>(scene: &Scene, image_size: usize, batch: usize, seed: u64) -> Result<Workload<T>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let images = Tensor::from_shape_simple_fn(vec![batch, 2, image_size, image_size], || T::c(rng.random::<f64>()));
    let graphs: Vec<Graph<T>> = (0..batch).map(|_| random_graph(scene, &mut rng)).collect();
    let obs = ObsBatch::new(ImageBatch::new(images)?, GraphBatch::from_graphs(&graphs)?)?;
    let action = Tensor::from_shape_simple_fn(vec![batch, 2 * scene.uavs], || T::c(gaussian(&mut rng)));
    let advantage = Tensor::from_shape_simple_fn(vec![batch], || T::c(gaussian(&mut rng)));
    Ok(Workload { obs, action, advantage })
}

/// The reference benchmark's loss on a recording tape:
/// `-(logp(action) * advantage).mean() + 0.5 (value^2).mean()`, a PPO-shaped objective whose
/// backward touches every parameter.
pub fn bench_loss<T: Real>(model: &ActorCritic<T>, tape: &mut Tape<T>, p: &Bound, w: &Workload<T>) -> Result<Var> {
    let out = model.forward(tape, p, &w.obs)?;
    let act = tape.constant(w.action.clone());
    let adv = tape.constant(w.advantage.clone());
    let logp = gaussian_log_prob(tape, out.mean, out.log_std, act)?;
    let pg = tape.mul(logp, adv)?;
    let pg = tape.mean_all(pg);
    let pg = tape.neg(pg);
    let v2 = tape.square(out.value);
    let vl = tape.mean_all(v2);
    let vl = tape.mul_scalar(vl, T::c(0.5));
    Ok(tape.add(pg, vl)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn graphs_follow_the_reference_rules() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let g: Graph<f64> = random_graph(&Scene::SPEC, &mut rng);
        let n = Scene::SPEC.nodes();
        let e = g.src.len();
        assert_eq!(g.node_features.shape(), [n, 8]);
        // The last n edges are the self-loops, with zero features.
        assert!((0..n).all(|i| g.src[e - n + i] == i && g.dst[e - n + i] == i));
        assert!((e - n..e).all(|i| g.edge_features.index_axis(ndarray::Axis(0), i).iter().all(|&v| v == 0.0)));
        for i in 0..e - n {
            let (s, d) = (g.src[i], g.dst[i]);
            assert!(s < 4 || d < 4, "every link has a UAV end");
            let dist = g.edge_features[[i, 2]] * 1000.0;
            let station = s >= 104 || d >= 104;
            assert!(dist <= if station { 80.0 } else { 350.0 } + 1e-9);
            let dx = g.node_features[[d, 3]] - g.node_features[[s, 3]];
            assert!((g.edge_features[[i, 0]] - dx).abs() < 1e-12);
        }
        // About 38% of users fall within 350 m of a given UAV (less at the edges).
        assert!((100..600).contains(&(e - n)), "{} links", e - n);
    }

    #[test]
    fn same_seed_same_workload() {
        let a = workload::<f32>(&Scene::SPEC, 64, 3, 7).unwrap();
        let b = workload::<f32>(&Scene::SPEC, 64, 3, 7).unwrap();
        assert_eq!((a.obs, a.action, a.advantage), (b.obs, b.action, b.advantage));
    }
}
