//! Observation and action spaces: their shapes and bounds (Gymnasium's `Discrete` and `Box`).

/// A space of observations or actions.
#[derive(Clone, Debug, PartialEq)]
pub enum Space {
    /// Actions `0..n`.
    Discrete { n: usize },
    /// Vectors `lo[i] <= x[i] <= hi[i]`.
    Box { lo: Vec<f32>, hi: Vec<f32> },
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
}
