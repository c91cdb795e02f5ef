//! An estimate as a person asks for it: Algorithm 1 at a state given in f64 ([`estimate_at`])
//! and its report ([`EstimateReport`]) — what `vigil estimate --json` prints and the Python
//! package's `estimate` returns, one definition for both; and how many samples such an
//! estimate may ask for ([`MAX_ESTIMATE_SAMPLES`]).

use crate::estimator::{Estimate, ViolationEstimator};
use crate::property::Property;
use crate::SpecError;
use serde::Serialize;
use vigil_nn::Network;

/// Most samples per property one estimate may be asked for (the command line's `--samples` of
/// `estimate`, `check` and `verify`, the Python package's `samples=`): 10^9, about a minute of
/// forward passes of the navigation policy. A larger count would run for hours with nothing
/// printed. (A learner's or evaluation's samples per step have their own, smaller cap.)
pub const MAX_ESTIMATE_SAMPLES: u64 = 1_000_000_000;

/// Algorithm 1 at `state` (f64, compared with the input sets exactly, so a state typed on an
/// edge of a box is inside), or over every property's whole input set without one: the
/// properties whose input set contains the state are sampled, with `samples` samples each
/// from the stream of `seed`. The estimate's `active[..].index` are indices into
/// `properties`.
///
/// ```
/// use vigil_nn::{Activation, Init, Network};
/// use vigil_spec::{estimate_at, BoxRegion, OutputRegion, Property};
///
/// let net = Network::random(&[2, 8, 2], Activation::Relu, Activation::Identity,
///                           Init::Orthogonal { gain: 1.0 }, 1);
/// let left = Property::new("left", BoxRegion::new(vec![0.0, 0.0], vec![0.5, 1.0])?,
///                          OutputRegion::argmax_is(2, 0)?);
/// let right = Property::new("right", BoxRegion::new(vec![0.5, 0.0], vec![1.0, 1.0])?,
///                           OutputRegion::argmax_is(2, 1)?);
/// let properties = [left, right];
/// let e = estimate_at(&net, &properties, Some(&[0.75, 0.5]), 100, 7)?;
/// assert_eq!((e.active.len(), e.active[0].index, e.samples), (1, 1, 100));
/// let report = e.report(&properties)?;
/// assert!(!report.properties[0].active && report.properties[1].active);
/// # Ok::<(), vigil_spec::SpecError>(())
/// ```
pub fn estimate_at(
    net: &Network,
    properties: &[Property],
    state: Option<&[f64]>,
    samples: usize,
    seed: u64,
) -> Result<Estimate, SpecError> {
    let active: Vec<usize> = (0..properties.len())
        .filter(|&k| state.is_none_or(|s| properties[k].input.contains_f64(s)))
        .collect();
    let subset: Vec<Property> = active.iter().map(|&k| properties[k].clone()).collect();
    let mut estimate = ViolationEstimator::new(samples, seed)?.estimate(net, None, &subset)?;
    for a in &mut estimate.active {
        a.index = active[a.index];
    }
    Ok(estimate)
}

/// An estimate with its 95% intervals and a line for every property, active or not: the
/// object `vigil estimate --json` prints (before the command adds its inputs and timing) and
/// the Python package's `estimate` returns. Serialized, its keys are the field names.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EstimateReport {
    /// Samples over all active properties.
    pub samples: u64,
    /// Unsafe samples over all active properties.
    pub violations: u64,
    /// The pooled violation ([`Estimate::violation`]).
    pub violation: f64,
    /// Its 95% Clopper–Pearson interval ([`Estimate::interval`]).
    pub ci95: (f64, f64),
    /// How many properties were active.
    pub active_properties: usize,
    /// One entry per property, in the order given.
    pub properties: Vec<PropertyReport>,
}

/// One property's line of an [`EstimateReport`]. A property whose input set does not contain
/// the state reads inactive, 0 samples, 0 violations, violation 0 and the interval [0, 1].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PropertyReport {
    /// The property's name.
    pub property: String,
    /// Whether its input set contains the state (it was sampled).
    pub active: bool,
    /// Samples drawn from its input set.
    pub samples: u64,
    /// Samples whose output lies in the unsafe region.
    pub violations: u64,
    /// `violations / samples`.
    pub violation: f64,
    /// The 95% Clopper–Pearson interval of the violation.
    pub ci95: (f64, f64),
}

impl Estimate {
    /// The report of this estimate of `properties` (the list it was computed on, as
    /// [`estimate_at`] takes it: `active[..].index` index into it).
    pub fn report(&self, properties: &[Property]) -> Result<EstimateReport, SpecError> {
        let per_property = properties
            .iter()
            .enumerate()
            .map(|(i, p)| {
                Ok(match self.active.iter().find(|a| a.index == i) {
                    Some(a) => PropertyReport {
                        property: a.name.clone(),
                        active: true,
                        samples: a.samples,
                        violations: a.violations,
                        violation: a.violation,
                        ci95: a.interval(0.95)?,
                    },
                    None => PropertyReport {
                        property: p.name.clone(),
                        active: false,
                        samples: 0,
                        violations: 0,
                        violation: 0.0,
                        ci95: (0.0, 1.0),
                    },
                })
            })
            .collect::<Result<Vec<_>, SpecError>>()?;
        Ok(EstimateReport {
            samples: self.samples,
            violations: self.violations,
            violation: self.violation,
            ci95: self.interval(0.95)?,
            active_properties: self.active.len(),
            properties: per_property,
        })
    }
}
