//! The algorithm registry: every algorithm vigil trains by name, in one table that the command
//! line, the experiment grid, the Python package and the Safe-DroneRun benchmark all read.
//!
//! A name is the learner's (`PPO`, `LPPO`, `DuelDDQN`) followed by what is added to it: the
//! penalty (`_cost`, `_violation`), the property loss (`_hinge`, `_certified`) and the shield
//! (`_shielded`) — [`Config::name`](crate::Config::name) of any configuration, registered or
//! not. [`ALGORITHMS`] lists the ones vigil ships a configuration for
//! (`configs/<task>/<config>.toml`), in the order of the reproduction's tables.
//!
//! ```
//! let entry = vigil_rl::registered("PPO_violation").unwrap();
//! assert_eq!(entry.algorithm, vigil_rl::Algorithm::Ppo);
//! assert_eq!(entry.penalty, vigil_rl::PenaltyKind::Violation);
//! assert_eq!(entry.config, "ppo-violation");
//! assert!(entry.is_paper() && entry.trains_continuous());
//! ```

use crate::config::{Algorithm, Config, PenaltyKind, PropertyLossMode};
use crate::dqn::Dqn;
use crate::learner::Learner;
use crate::ppo::Ppo;
use crate::RlError;
use vigil_env::{Env, Space};
use vigil_spec::Property;

/// One registered algorithm: a learner, its penalty and what is added to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Registered {
    /// The paper's name (`PPO_violation`), [`algorithm_name`] of the rest of the entry.
    pub name: &'static str,
    /// The learner.
    pub algorithm: Algorithm,
    /// The reward penalty Z.
    pub penalty: PenaltyKind,
    /// The property loss beside the learner's, if any.
    pub property_loss: Option<PropertyLossMode>,
    /// Acts and learns under the property shield (`ppo.shielded`).
    pub shielded: bool,
    /// The stem of its shipped configuration files, `configs/<task>/<config>.toml` (also the
    /// directory name of its runs in a grid).
    pub config: &'static str,
}

impl Registered {
    /// One of the paper's algorithms (no property loss, no shield): what the paper trains
    /// and what `vigil.train` of the Python package takes by name.
    pub fn is_paper(&self) -> bool {
        self.property_loss.is_none() && !self.shielded
    }

    /// Trains on continuous actions too (a policy-gradient learner).
    pub fn trains_continuous(&self) -> bool {
        self.algorithm.is_policy_gradient()
    }
}

const fn entry(
    name: &'static str,
    algorithm: Algorithm,
    penalty: PenaltyKind,
    property_loss: Option<PropertyLossMode>,
    shielded: bool,
    config: &'static str,
) -> Registered {
    Registered { name, algorithm, penalty, property_loss, shielded, config }
}

/// Every algorithm vigil ships a configuration for, in the reproduction's order.
pub const ALGORITHMS: [Registered; 9] = {
    use Algorithm::{DuelDdqn, Lppo, Ppo};
    use PenaltyKind::{Cost, None as Plain, Violation};
    use PropertyLossMode::Certified;
    [
        entry("PPO", Ppo, Plain, None, false, "ppo"),
        entry("PPO_cost", Ppo, Cost, None, false, "ppo-cost"),
        entry("PPO_violation", Ppo, Violation, None, false, "ppo-violation"),
        entry("LPPO", Lppo, Plain, None, false, "lppo"),
        entry(
            "PPO_violation_certified",
            Ppo,
            Violation,
            Some(Certified),
            false,
            "ppo-violation-certified",
        ),
        entry("PPO_violation_shielded", Ppo, Violation, None, true, "ppo-violation-shielded"),
        entry("DuelDDQN", DuelDdqn, Plain, None, false, "duel-ddqn"),
        entry("DuelDDQN_cost", DuelDdqn, Cost, None, false, "duel-ddqn-cost"),
        entry("DuelDDQN_violation", DuelDdqn, Violation, None, false, "duel-ddqn-violation"),
    ]
};

/// The registered algorithm called `name` (`PPO_violation`, …).
pub fn registered(name: &str) -> Option<&'static Registered> {
    ALGORITHMS.iter().find(|a| a.name == name)
}

impl Algorithm {
    /// The paper's name of the learner: `PPO`, `LPPO` or `DuelDDQN`.
    pub fn label(self) -> &'static str {
        match self {
            Algorithm::Ppo => "PPO",
            Algorithm::Lppo => "LPPO",
            Algorithm::DuelDdqn => "DuelDDQN",
        }
    }

    /// A policy-gradient learner (PPO, LPPO): it has a `[ppo]` section, acts on continuous
    /// actions too and may train under the shield.
    pub fn is_policy_gradient(self) -> bool {
        matches!(self, Algorithm::Ppo | Algorithm::Lppo)
    }
}

/// The learner of `config.algorithm` for environments with these spaces whose hard-coded
/// properties are `properties`: where each [`Algorithm`] meets its implementation.
pub(crate) fn learner<E: Env>(
    config: &Config,
    observation: &Space,
    action: &Space,
    properties: &[Property],
) -> Result<Box<dyn Learner<E>>, RlError> {
    Ok(match config.algorithm {
        Algorithm::Ppo | Algorithm::Lppo => {
            Box::new(Ppo::for_run(config, observation, action, properties)?)
        }
        Algorithm::DuelDdqn => Box::new(Dqn::for_run(config, observation, action, properties)?),
    })
}

/// The name of a learner with a penalty, a property loss and the shield: the learner's, then
/// `_cost` / `_violation`, `_hinge` / `_certified`, `_shielded`.
pub fn algorithm_name(
    algorithm: Algorithm,
    penalty: PenaltyKind,
    property_loss: Option<PropertyLossMode>,
    shielded: bool,
) -> String {
    let mut name = algorithm.label().to_string();
    name.push_str(match penalty {
        PenaltyKind::None => "",
        PenaltyKind::Cost => "_cost",
        PenaltyKind::Violation => "_violation",
    });
    name.push_str(match property_loss {
        None => "",
        Some(PropertyLossMode::Sampled) => "_hinge",
        Some(PropertyLossMode::Certified) => "_certified",
    });
    if shielded {
        name.push_str("_shielded");
    }
    name
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_entry_is_named_by_its_parts_and_names_are_distinct() {
        for a in &ALGORITHMS {
            assert_eq!(a.name, algorithm_name(a.algorithm, a.penalty, a.property_loss, a.shielded));
            assert_eq!(registered(a.name), Some(a));
        }
        let mut configs: Vec<&str> = ALGORITHMS.iter().map(|a| a.config).collect();
        configs.sort();
        configs.dedup();
        assert_eq!(configs.len(), ALGORITHMS.len());
        assert_eq!(registered("SAC"), None);
    }

    /// Each shipped configuration is the entry whose file it is: same learner, penalty,
    /// property loss and shield, so the same name.
    #[test]
    fn the_shipped_configurations_are_their_entries() {
        let configs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut tasks = 0;
        for task in std::fs::read_dir(&configs).unwrap() {
            let task = task.unwrap().path();
            tasks += 1;
            for a in &ALGORITHMS {
                let config = Config::load(&task.join(format!("{}.toml", a.config))).unwrap();
                assert_eq!(config.name(), a.name, "{}", task.display());
                assert_eq!(config.algorithm, a.algorithm);
                assert_eq!(config.penalty.kind, a.penalty);
                assert_eq!(config.property_loss.map(|l| l.mode), a.property_loss);
                assert_eq!(config.ppo.is_some_and(|p| p.shielded), a.shielded);
            }
        }
        assert!(tasks >= 4);
    }
}
