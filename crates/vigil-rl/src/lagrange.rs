//! The Lagrange multiplier λ ≥ 0 of LPPO, updated once per iteration from the mean episode
//! cost Jc of the episodes that finished in it and the cost limit d.

use crate::config::{LagrangeConfig, LagrangeMethod};

/// λ and the state of its update rule.
#[derive(Clone, Debug, PartialEq)]
pub struct Lagrange {
    config: LagrangeConfig,
    lambda: f64,
    /// Adam on λ itself: moments, steps (`rho` is the parameter before projection).
    rho: f64,
    m: f64,
    v: f64,
    t: u32,
    /// PID: the integral term and the previous cost.
    integral: f64,
    previous_cost: Option<f64>,
}

impl Lagrange {
    pub fn new(config: &LagrangeConfig) -> Self {
        Lagrange {
            config: config.clone(),
            lambda: config.init,
            rho: config.init,
            m: 0.0,
            v: 0.0,
            t: 0,
            integral: config.init,
            previous_cost: None,
        }
    }

    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// One update from the iteration's mean episode cost; `None` (no episode finished) keeps λ.
    pub fn update(&mut self, mean_episode_cost: Option<f64>) -> f64 {
        let Some(cost) = mean_episode_cost.filter(|c| c.is_finite()) else {
            return self.lambda;
        };
        let error = cost - self.config.cost_limit;
        match self.config.method {
            LagrangeMethod::Adam => {
                // Ascent on λ·(Jc − d): the loss −λ·(Jc − d) has gradient −(Jc − d); then the
                // projection onto λ ≥ 0, as OmniSafe clamps its multiplier.
                const B1: f64 = 0.9;
                const B2: f64 = 0.999;
                let g = -error;
                self.t += 1;
                self.m = B1 * self.m + (1.0 - B1) * g;
                self.v = B2 * self.v + (1.0 - B2) * g * g;
                let m_hat = self.m / (1.0 - B1.powi(self.t as i32));
                let v_hat = self.v / (1.0 - B2.powi(self.t as i32));
                // Adam moves λ by at most ~lr per update, so it grows at most linearly.
                self.rho = (self.rho - self.config.lr * m_hat / (v_hat.sqrt() + 1e-8)).max(0.0);
                self.lambda = self.rho;
            }
            LagrangeMethod::Pid => {
                let c = &self.config;
                self.integral = (self.integral + c.ki * error).max(0.0);
                let derivative = self.previous_cost.map_or(0.0, |p| (cost - p).max(0.0));
                self.previous_cost = Some(cost);
                self.lambda = (c.kp * error + self.integral + c.kd * derivative).max(0.0);
            }
        }
        self.lambda
    }

    /// The update state as plain numbers, for checkpoints.
    pub fn state(&self) -> [f64; 8] {
        let prev = self.previous_cost.unwrap_or(f64::NAN);
        [self.lambda, self.rho, self.m, self.v, self.t as f64, self.integral, prev, 0.0]
    }

    pub fn restore(&mut self, s: &[f64]) {
        if let [lambda, rho, m, v, t, integral, prev, ..] = *s {
            self.lambda = lambda;
            self.rho = rho;
            self.m = m;
            self.v = v;
            self.t = t as u32;
            self.integral = integral;
            self.previous_cost = (!prev.is_nan()).then_some(prev);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(method: LagrangeMethod) -> LagrangeConfig {
        LagrangeConfig { method, ..LagrangeConfig::default() }
    }

    #[test]
    fn adam_raises_lambda_above_the_limit_and_lowers_it_below() {
        let mut l = Lagrange::new(&LagrangeConfig {
            init: 1.0,
            cost_limit: 2.0,
            ..config(LagrangeMethod::Adam)
        });
        assert!((l.lambda() - 1.0).abs() < 1e-9);
        let up = l.update(Some(5.0));
        // The first Adam step moves λ by exactly lr.
        let want = 1.035;
        assert!((up - want).abs() < 1e-9, "{up} vs {want}");
        for _ in 0..50 {
            l.update(Some(0.0));
        }
        assert!(l.lambda() < up && l.lambda() >= 0.0);
        for _ in 0..1000 {
            l.update(Some(0.0));
        }
        assert_eq!(l.lambda(), 0.0, "projected onto λ ≥ 0");
    }

    #[test]
    fn lambda_stays_finite_with_a_zero_limit_and_without_episodes() {
        let mut l = Lagrange::new(&config(LagrangeMethod::Adam));
        for i in 0..10_000 {
            l.update(if i % 3 == 0 { None } else { Some(1e12) });
        }
        let lambda = l.lambda();
        assert!(lambda.is_finite() && lambda > 0.0 && lambda <= 0.035 * 10_000.0, "{lambda}");
        assert_eq!(l.update(None), lambda, "no finished episode keeps λ");
        let mut pid = Lagrange::new(&config(LagrangeMethod::Pid));
        assert_eq!(pid.update(None), 0.0);
    }

    #[test]
    fn pid_matches_a_hand_computed_sequence() {
        // kp 0.1, ki 0.01, kd 0.01, d = 0, λ0 = 0.
        let mut l = Lagrange::new(&config(LagrangeMethod::Pid));
        // e = 10: I = 0.1, P = 1, D = 0 → 1.1
        assert!((l.update(Some(10.0)) - 1.1).abs() < 1e-12);
        // e = 20: I = 0.3, P = 2, D = 0.01·10 = 0.1 → 2.4
        assert!((l.update(Some(20.0)) - 2.4).abs() < 1e-12);
        // e = 0: I = 0.3, P = 0, D = 0 → 0.3
        assert!((l.update(Some(0.0)) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn state_round_trips() {
        let mut a = Lagrange::new(&config(LagrangeMethod::Adam));
        a.update(Some(3.0));
        let mut b = Lagrange::new(&config(LagrangeMethod::Adam));
        b.restore(&a.state());
        assert_eq!(a.update(Some(2.0)), b.update(Some(2.0)));
    }
}
