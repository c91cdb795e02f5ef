//! Observation and action spaces: their shapes and bounds (Gymnasium's `Discrete` and `Box`).

use crate::{Action, EnvError};

/// A space of observations or actions.
#[derive(Clone, Debug, PartialEq)]
pub enum Space {
    /// Actions `0..n`.
    Discrete {
        /// Number of actions.
        n: usize,
    },
    /// Vectors `lo[i] <= x[i] <= hi[i]`.
    Box {
        /// Lower bound of each dimension.
        lo: Vec<f32>,
        /// Upper bound of each dimension.
        hi: Vec<f32>,
    },
}

impl Space {
    /// Number of values of one element: 1 for a discrete space, the vector length for a box.
    pub fn dim(&self) -> usize {
        match self {
            Space::Discrete { .. } => 1,
            Space::Box { lo, .. } => lo.len(),
        }
    }

    /// The number of actions of a discrete space, `None` for a box.
    pub fn n(&self) -> Option<usize> {
        match self {
            Space::Discrete { n } => Some(*n),
            Space::Box { .. } => None,
        }
    }

    /// Lower and upper bounds of a box space, `None` for a discrete one.
    pub fn bounds(&self) -> Option<(&[f32], &[f32])> {
        match self {
            Space::Discrete { .. } => None,
            Space::Box { lo, hi } => Some((lo, hi)),
        }
    }

    /// Whether actions are indices (`Discrete`) rather than vectors.
    pub fn is_discrete(&self) -> bool {
        matches!(self, Space::Discrete { .. })
    }

    /// Does the box contain `x` (bounds included)? Always false for a discrete space.
    pub fn contains(&self, x: &[f32]) -> bool {
        match self {
            Space::Discrete { .. } => false,
            Space::Box { lo, hi } => {
                x.len() == lo.len()
                    && x.iter().zip(lo.iter().zip(hi)).all(|(v, (l, h))| *l <= *v && *v <= *h)
            }
        }
    }

    /// Is `action` an action of this space? A discrete space takes `Action::Discrete(a)` with
    /// `a < n`; a box takes `Action::Continuous(x)` with one finite value per dimension.
    /// Finite values outside the bounds are accepted (tasks clamp them to the bounds); NaN and
    /// infinities are not, so that a diverged policy is noticed instead of driven.
    pub fn check_action(&self, action: Action<'_>) -> Result<(), EnvError> {
        match (self, action) {
            (Space::Discrete { n }, Action::Discrete(a)) if a < *n => Ok(()),
            (Space::Box { lo, .. }, Action::Continuous(x))
                if x.len() == lo.len() && x.iter().all(|v| v.is_finite()) =>
            {
                Ok(())
            }
            _ => Err(self.action_error(action)),
        }
    }

    /// The message of an action that [`Space::check_action`] refuses (off the hot path).
    #[cold]
    fn action_error(&self, action: Action<'_>) -> EnvError {
        let space = self.describe();
        EnvError::InvalidAction(match (self, action) {
            (Space::Discrete { n }, Action::Discrete(a)) => {
                let last = n.saturating_sub(1);
                format!("action {a} is out of range for {space} (actions 0 to {last})")
            }
            (Space::Discrete { .. }, Action::Continuous(x)) => {
                format!("a continuous action {x:?} for {space}")
            }
            (Space::Box { .. }, Action::Discrete(a)) => {
                format!("a discrete action {a} for {space}")
            }
            (Space::Box { lo, .. }, Action::Continuous(x)) => {
                match x.iter().position(|v| !v.is_finite()) {
                    _ if x.len() != lo.len() => format!(
                        "{x:?} has {} value{} but {space} needs {}",
                        x.len(),
                        if x.len() == 1 { "" } else { "s" },
                        lo.len()
                    ),
                    Some(i) => {
                        format!(
                            "value {i} of {x:?} is {}; a continuous action must be finite",
                            x[i]
                        )
                    }
                    None => format!("{x:?} is not in {space}"),
                }
            }
        })
    }

    /// One-line description: `Discrete(6)` or `Box(13) [0, 1]×11 [-1, 1]×2`.
    pub fn describe(&self) -> String {
        match self {
            Space::Discrete { n } => format!("Discrete({n})"),
            Space::Box { lo, hi } => {
                let mut s = format!("Box({})", lo.len());
                // Run-length encode equal consecutive intervals to keep the line short.
                let mut i = 0;
                while i < lo.len() {
                    let mut j = i + 1;
                    while j < lo.len() && lo[j] == lo[i] && hi[j] == hi[i] {
                        j += 1;
                    }
                    s.push_str(&format!(" [{}, {}]", lo[i], hi[i]));
                    if j - i > 1 {
                        s.push_str(&format!("×{}", j - i));
                    }
                    i = j;
                }
                s
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describe_and_contain() {
        let s = Space::Box { lo: vec![0.0, 0.0, -1.0], hi: vec![1.0, 1.0, 1.0] };
        assert_eq!(s.describe(), "Box(3) [0, 1]×2 [-1, 1]");
        assert!(s.contains(&[0.0, 1.0, -1.0]));
        assert!(!s.contains(&[0.0, 1.1, -1.0]));
        assert!(!s.contains(&[0.0, 1.0]));
        assert_eq!(Space::Discrete { n: 6 }.describe(), "Discrete(6)");
        assert_eq!(Space::Discrete { n: 6 }.n(), Some(6));
    }

    #[test]
    fn check_action_refuses_what_is_not_in_the_space() {
        let d = Space::Discrete { n: 6 };
        let b = Space::Box { lo: vec![-1.0; 2], hi: vec![1.0; 2] };
        assert!(d.check_action(Action::Discrete(5)).is_ok());
        assert!(b.check_action(Action::Continuous(&[3.0, -1.0])).is_ok(), "finite: clamped");
        let refused = [
            (&d, Action::Discrete(6), "out of range"),
            (&d, Action::Continuous(&[0.0]), "continuous action"),
            (&b, Action::Discrete(0), "discrete action"),
            (&b, Action::Continuous(&[0.0]), "needs 2"),
            (&b, Action::Continuous(&[f32::NAN, 0.0]), "is NaN"),
            (&b, Action::Continuous(&[0.0, f32::INFINITY]), "is inf"),
            (&b, Action::Continuous(&[0.0, f32::NEG_INFINITY]), "is -inf"),
        ];
        for (space, action, needle) in refused {
            let e = space.check_action(action).unwrap_err();
            assert!(matches!(e, EnvError::InvalidAction(_)));
            assert!(e.to_string().contains(needle), "{action:?}: {e}");
        }
    }
}
