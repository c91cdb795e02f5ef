//! The columns of `progress.csv` (and tags of the TensorBoard events) as a type: a learner
//! fills a [`Metrics`] row by [`Metric`], so a misspelt column does not compile, and a column
//! of the run's header that nothing filled in a row is written as NaN (no value this row).

/// Defines [`Metric`] from one line per column (its doc, its variant, its name in
/// `progress.csv`), so that the variants, [`Metric::ALL`] and [`Metric::name`] cannot disagree.
macro_rules! metrics {
    ($($(#[doc = $doc:literal])* $variant:ident => $name:literal,)*) => {
        /// One column of a run's `progress.csv` (OmniSafe's names). Which columns a run has
        /// depends on its algorithm, penalty and property loss; they appear in the order of
        /// this enum.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum Metric {
            $($(#[doc = $doc])* $variant,)*
        }

        impl Metric {
            /// Every column, in the order of the enum (and of every run's header).
            pub const ALL: &'static [Metric] = &[$(Metric::$variant),*];

            /// The column's name in `progress.csv`.
            pub fn name(self) -> &'static str {
                match self {
                    $(Metric::$variant => $name,)*
                }
            }
        }
    };
}

metrics! {
    /// The logged row's index (a PPO iteration, a DQN block).
    Epoch => "Train/Epoch",
    /// Environment steps done.
    TotalEnvSteps => "TotalEnvSteps",
    /// The task's return per episode (without the penalty), mean over the recent episodes.
    EpRet => "Metrics/EpRet",
    /// Σ cost per episode.
    EpCost => "Metrics/EpCost",
    /// Steps per episode.
    EpLen => "Metrics/EpLen",
    /// Goals reached per episode.
    EpSuccess => "Metrics/EpSuccess",
    /// Σ vₜ per episode over the task's hard-coded properties.
    EpViolation => "Metrics/EpViolation",
    /// Σ vₜ per episode over the penalty's properties, online ones included (violation
    /// penalty only).
    EpPenaltyViolation => "Metrics/EpPenaltyViolation",
    /// Steps per episode inside some property's box.
    EpActiveSteps => "Metrics/EpActiveSteps",
    /// Active properties per step over the row.
    PropertiesActive => "Metrics/PropertiesActive",
    /// Online properties kept.
    OnlineProperties => "Metrics/OnlineProperties",
    /// LPPO's λ.
    LagrangeMultiplier => "Metrics/LagrangeMultiplier",
    /// LPPO's cost critic loss.
    LossCostCritic => "Loss/Loss_cost_critic",
    /// PPO's approximate KL divergence per update.
    Kl => "Train/KL",
    /// The policy's entropy.
    Entropy => "Train/Entropy",
    /// PPO's clipped surrogate loss.
    LossPi => "Loss/Loss_pi",
    /// The value loss.
    LossRewardCritic => "Loss/Loss_reward_critic",
    /// The share of clipped ratios.
    ClipFraction => "Train/ClipFraction",
    /// Epochs done (fewer when the target KL stopped them).
    StopIter => "Train/StopIter",
    /// The learning rate.
    LearningRate => "Train/LR",
    /// The Gaussian policy's mean standard deviation.
    PolicyStd => "Train/PolicyStd",
    /// DQN's ε.
    Epsilon => "Train/Epsilon",
    /// DQN's Huber loss.
    LossQ => "Loss/Loss_q",
    /// DQN's mean Q-value.
    QMean => "Train/QMean",
    /// The sampled property hinge.
    LossProperty => "Loss/Loss_property",
    /// The certified property hinge on bounds.
    LossPropertyBound => "Loss/Loss_property_bound",
    /// The bound's weight β.
    PropertyBeta => "Train/PropertyBeta",
    /// The share of sub-boxes proven safe.
    PropertyBoxesProven => "Metrics/PropertyBoxesProven",
    /// Environment steps per second over the row (wall clock).
    Fps => "Time/FPS",
    /// Seconds trained (wall clock).
    TotalSeconds => "Time/Total",
}

impl Metric {
    /// How many columns there are.
    const COUNT: usize = Metric::ALL.len();

    /// The column called `name` (`Metrics/EpRet`, …).
    pub fn from_name(name: &str) -> Option<Metric> {
        Metric::ALL.iter().copied().find(|m| m.name() == name)
    }
}

/// One logged row's values by [`Metric`]; NaN where nothing was measured.
#[derive(Clone, Debug)]
pub(crate) struct Metrics([f64; Metric::COUNT]);

impl Default for Metrics {
    fn default() -> Self {
        Metrics([f64::NAN; Metric::COUNT])
    }
}

impl Metrics {
    /// Records `value` for `metric`.
    pub fn set(&mut self, metric: Metric, value: f64) {
        self.0[metric as usize] = value;
    }

    /// The values of `columns`, in their order.
    pub fn values(&self, columns: &[Metric]) -> Vec<f64> {
        columns.iter().map(|c| self.0[*c as usize]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_distinct_in_order_and_unset_values_are_nan() {
        for (k, &m) in Metric::ALL.iter().enumerate() {
            assert_eq!(m as usize, k);
            assert_eq!(Metric::from_name(m.name()), Some(m));
        }
        assert_eq!(Metric::from_name("Train/Kl"), None);
        let mut row = Metrics::default();
        row.set(Metric::Kl, 0.5);
        let values = row.values(&[Metric::Kl, Metric::LossQ]);
        assert_eq!(values[0], 0.5);
        assert!(values[1].is_nan());
    }
}
