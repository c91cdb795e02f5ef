//! The network-driven policy that evaluation, the Python binding and the ROS node share: the
//! arg-max of a discrete policy's outputs (logits or Q-values; the first maximum wins), or a
//! continuous policy's output (the Gaussian's mean) clamped to the action box.

use vigil_env::Policy;
use vigil_env::{Action, Space};
use vigil_nn::{Network, Workspace};

/// Acts with a trained network, allocation-free after the first action.
///
/// # Panics
/// [`Policy::act`] and [`NetworkPolicy::outputs`] panic when the observation does not have the
/// length of the observation space given to [`NetworkPolicy::new`].
#[derive(Clone, Debug)]
pub struct NetworkPolicy {
    net: Network,
    ws: Workspace,
    /// Continuous action bounds; `None` for a discrete policy.
    bounds: Option<(Vec<f32>, Vec<f32>)>,
    action: Vec<f32>,
}

/// Index of the first maximum (NaN never wins).
pub fn argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if *v > values[best] {
            best = i;
        }
    }
    best
}

impl NetworkPolicy {
    /// Errors unless the network fits the spaces: one input per observation value, one output
    /// per discrete action or per action dimension.
    pub fn new(net: Network, observation: &Space, action: &Space) -> Result<Self, String> {
        if net.inputs() != observation.dim() {
            return Err(format!(
                "the network has {} inputs but the task observes {} values",
                net.inputs(),
                observation.dim()
            ));
        }
        let (want, bounds) = match action {
            Space::Discrete { n } => (*n, None),
            Space::Box { lo, hi } => (lo.len(), Some((lo.clone(), hi.clone()))),
        };
        if net.outputs() != want {
            return Err(format!(
                "the network has {} outputs but the task's action space {} needs {want}",
                net.outputs(),
                action.describe()
            ));
        }
        Ok(NetworkPolicy { net, ws: Workspace::default(), bounds, action: vec![0.0; want] })
    }

    /// The network that picks the actions.
    pub fn network(&self) -> &Network {
        &self.net
    }

    /// The network's outputs for `obs` (logits, Q-values or the action mean).
    ///
    /// # Panics
    /// When `obs` is not one observation of the space given to [`NetworkPolicy::new`] (as
    /// [`Policy::act`] does: observations come from the task, not from user input).
    pub fn outputs(&mut self, obs: &[f32]) -> &[f32] {
        self.net.forward_one(obs, &mut self.ws).expect("observation size checked in new")
    }
}

impl Policy for NetworkPolicy {
    fn act(&mut self, obs: &[f32]) -> Action<'_> {
        let out = self.net.forward_one(obs, &mut self.ws).expect("observation size checked in new");
        match &self.bounds {
            None => Action::Discrete(argmax(out)),
            Some((lo, hi)) => {
                for (a, ((v, l), h)) in self.action.iter_mut().zip(out.iter().zip(lo).zip(hi)) {
                    // A non-finite output is passed on for the task to reject.
                    *a = if v.is_finite() { v.clamp(*l, *h) } else { *v };
                }
                Action::Continuous(&self.action)
            }
        }
    }
}
