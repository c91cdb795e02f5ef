//! Simple policies that need no network: a seeded uniform random policy (benchmarks, baselines)
//! and a scripted go-to-goal policy with lidar avoidance (pictures, smoke tests).

use crate::nav::NavEnv;
use crate::{Action, Space};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Something that picks an action from an observation.
pub trait Policy {
    /// The action for observation `obs` (may borrow the policy's own buffer).
    fn act(&mut self, obs: &[f32]) -> Action<'_>;
}

/// Uniform random actions from a seeded generator (no allocation per action).
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    rng: Xoshiro256PlusPlus,
    n: usize,
    buf: Vec<f32>,
}

impl RandomPolicy {
    /// A random policy over `action_space`, seeded with `seed`.
    pub fn new(action_space: &Space, seed: u64) -> Self {
        let (n, buf) = match action_space {
            Space::Discrete { n } => (*n, Vec::new()),
            Space::Box { lo, .. } => (0, vec![0.0; lo.len()]),
        };
        RandomPolicy { rng: Xoshiro256PlusPlus::seed_from_u64(seed), n, buf }
    }
}

impl Policy for RandomPolicy {
    #[inline]
    fn act(&mut self, _obs: &[f32]) -> Action<'_> {
        if self.buf.is_empty() {
            Action::Discrete(((self.rng.next_u64() as u128 * self.n as u128) >> 64) as usize)
        } else {
            for v in &mut self.buf {
                *v = ((self.rng.next_u64() >> 40) as f32 / (1u32 << 24) as f32) * 2.0 - 1.0;
            }
            Action::Continuous(&self.buf)
        }
    }
}

/// Scripted navigation: turn toward the goal, turn away from what is close ahead, drive when
/// the way is clear. Discrete tasks take the action whose (v, ω) is nearest to the wish.
#[derive(Clone, Debug)]
pub struct GreedyPolicy {
    rays: usize,
    table: Vec<(f64, f64)>,
    v_max: f64,
    w_max: f64,
    max_range: f64,
    buf: [f32; 2],
}

impl GreedyPolicy {
    /// The scripted policy for `env`'s robot and action table.
    pub fn new(env: &NavEnv) -> Self {
        let lim = env.limits();
        let table = env.action_table().to_vec();
        GreedyPolicy {
            rays: env.rays(),
            table,
            v_max: lim.max_linear_speed,
            w_max: lim.max_angular_speed,
            max_range: env.config().lidar.max_range,
            buf: [0.0; 2],
        }
    }
}

impl Policy for GreedyPolicy {
    fn act(&mut self, obs: &[f32]) -> Action<'_> {
        let n = self.rays;
        let heading = obs[n + 1] as f64 * std::f64::consts::PI;
        let mid = n / 2;
        // Nearest reading over the central two thirds of the scan (±60° for 11 rays over 180°).
        let span = (n / 3).max(1);
        let lo = mid.saturating_sub(span);
        let hi = (mid + span).min(n - 1);
        let front = obs[lo..=hi].iter().cloned().fold(1.0f32, f32::min) as f64 * self.max_range;
        let left: f64 = obs[..mid].iter().map(|v| *v as f64).sum();
        let right: f64 = obs[mid + 1..n].iter().map(|v| *v as f64).sum();
        let (v, w) = if front < 0.35 {
            (0.0, if left >= right { self.w_max } else { -self.w_max })
        } else {
            let w = (2.0 * heading).clamp(-self.w_max, self.w_max);
            let v = self.v_max
                * (1.0 - (heading.abs() / 1.0).min(1.0)).max(0.1)
                * (front / 0.8).min(1.0);
            (v, w)
        };
        if self.table.is_empty() {
            self.buf = [(2.0 * v / self.v_max - 1.0) as f32, (w / self.w_max) as f32];
            Action::Continuous(&self.buf)
        } else {
            let score = |&(tv, tw): &(f64, f64)| {
                ((tv - v) / self.v_max).powi(2) + ((tw - w) / self.w_max).powi(2)
            };
            let best = (0..self.table.len())
                .min_by(|&a, &b| score(&self.table[a]).total_cmp(&score(&self.table[b])))
                .unwrap_or(0);
            Action::Discrete(best)
        }
    }
}
