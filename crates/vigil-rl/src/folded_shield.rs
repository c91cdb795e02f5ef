//! The property shield folded into the policy network: one ReLU network that acts as the
//! network under [`crate::Shield`] does, so that the verifier can *prove* what the shield
//! enforces, and a robot runs it with no shield beside it.
//!
//! **The construction.** Each property's input set is a box cut by linear constraints; each
//! of its rows `a·x ≤ b` (a box bound that the observation space does not already impose, or
//! a linear constraint) gets a unit `r = relu((a·x − b) / w)` in the first layer, which is 0
//! inside the set and reaches 1 once the row is violated by `w`, the *band*: `band` × the
//! row's range over the property's box. The second layer adds, per property, `g = relu(1 −
//! Σ r)` over its rows: exactly 1 inside the set, exactly 0 outside its band. Later hidden
//! layers carry `g` through (`relu(g) = g`), and the output layer subtracts `M · g` from each
//! action the property forbids. The policy's own units see none of the new ones, so:
//!
//! - outside every property's band, the outputs are the network's own;
//! - inside the properties' sets, each action loses `M` per active property that forbids it.
//!   With `M` above every output gap over the boxes (twice IBP's bound, plus 1), the arg-max is
//!   the highest-output action among those forbidden by the fewest active properties: the
//!   shield's rule ([`crate::Shield`]) — so an action a property forbids is never the arg-max
//!   in its set while some action is allowed there, and interval bounds see it: every mask unit
//!   is stable over the set (`r`'s pre-activation is ≤ 0 there), so `g = 1` exactly.
//!
//! Only the band (a sliver outside each set, `band` of its width per constrained side) acts
//! differently from the shield, partly masked. Requires ReLU hidden layers (at least one) and
//! an identity output layer: the discrete policies PPO and DQN train. A network with one hidden
//! layer gets a pass-through layer (`relu(h) = h` for `h ≥ 0`) to compute `g` in.

use crate::{RlError, Shield};
use vigil_nn::{Activation, Dense, IntervalTape, Network, SpecBound};
use vigil_spec::Property;

/// The fraction of each constrained row's range over which a mask fades in (`vigil fold`'s
/// default `--band`).
pub const DEFAULT_BAND: f64 = 0.01;

/// One row `a·x ≤ b` of a property's input set, as its mask unit's weights `a / w` and bias
/// `−b / w`.
#[derive(Clone, Debug)]
struct MaskUnit {
    weight: Vec<f32>,
    bias: f32,
}

/// `net` with the shield of `properties` folded in (module docs). `domain` is the observation
/// space's box, when known: box bounds at or beyond it need no mask unit (no observation lies
/// outside it). `band` lies in (0, 1].
///
/// # Errors
/// As [`ShieldMask::new`] and [`ShieldMask::fold`].
pub fn fold_shield(
    net: &Network,
    properties: &[Property],
    domain: Option<(&[f32], &[f32])>,
    band: f64,
) -> Result<Network, RlError> {
    ShieldMask::new(properties, net.inputs(), net.outputs(), domain, band)?.fold(net)
}

/// The shield of a set of properties as masks: what [`fold_shield`] builds into a network, and
/// what PPO's `shielded` training adds to the logits it acts and learns with.
#[derive(Clone, Debug)]
pub struct ShieldMask {
    properties: Vec<Property>,
    /// Each property's mask units.
    units: Vec<Vec<MaskUnit>>,
    shield: Shield,
    band: f64,
}

fn invalid(message: String) -> RlError {
    RlError::Fold(message)
}

impl ShieldMask {
    /// The masks of `properties` over networks of `inputs` inputs and `actions` outputs.
    ///
    /// # Errors
    /// On a band outside (0, 1], no property, a property or a domain of other dimensions, or a
    /// property whose unsafe region holds no one-hot output (it forbids no action: nothing to
    /// mask).
    pub fn new(
        properties: &[Property],
        inputs: usize,
        actions: usize,
        domain: Option<(&[f32], &[f32])>,
        band: f64,
    ) -> Result<ShieldMask, RlError> {
        if !(band > 0.0 && band <= 1.0) {
            return Err(invalid(format!("the band must lie in (0, 1], got {band}")));
        }
        if properties.is_empty() {
            return Err(invalid("no property to fold".into()));
        }
        for p in properties {
            p.check_dims(inputs, actions)?;
        }
        if let Some((lo, hi)) = domain {
            if lo.len() != inputs || hi.len() != inputs {
                return Err(invalid(format!(
                    "the observation space has {} values but the network takes {inputs}",
                    lo.len()
                )));
            }
        }
        let shield = Shield::new(properties.to_vec(), actions)?;
        let forbids_none = |p: usize| (0..actions).all(|a| !shield.forbids(p, a));
        if let Some(p) = (0..properties.len()).find(|&p| forbids_none(p)) {
            return Err(invalid(format!(
                "property `{}` forbids no action (no one-hot output lies in its unsafe region): \
                 only arg-max properties of a discrete policy can be folded",
                vigil_nn::text::excerpt(&properties[p].name)
            )));
        }
        let units: Vec<Vec<MaskUnit>> =
            properties.iter().map(|p| mask_units(p, domain, band)).collect();
        for (p, units) in properties.iter().zip(&units) {
            let finite =
                |u: &MaskUnit| u.bias.is_finite() && u.weight.iter().all(|w| w.is_finite());
            if let Some(row) = units.iter().position(|u| !finite(u)) {
                return Err(invalid(format!(
                    "the band {band:?} is too narrow: row {row} of property `{}` would fade \
                     in over so small a width that its mask unit's weights overflow f32; use \
                     a wider band",
                    vigil_nn::text::excerpt(&p.name)
                )));
            }
        }
        Ok(ShieldMask { properties: properties.to_vec(), units, shield, band })
    }

    /// The properties the shield cannot make hold, as groups of indices: each property that
    /// forbids every action, and each pair whose boxes overlap and that forbid every action
    /// between them (where both sets hold, every action is forbidden by one; a polytope's
    /// constraints may keep the two sets apart, so such a pair may still be proven). Every
    /// other property holds in its whole set under the shield, so the folded network is
    /// proven on it.
    pub fn conflicts(&self) -> Vec<Vec<usize>> {
        let actions = self.shield.actions();
        let forbids_all =
            |ps: &[usize]| (0..actions).all(|a| ps.iter().any(|&p| self.shield.forbids(p, a)));
        let n = self.properties.len();
        let mut groups: Vec<Vec<usize>> =
            (0..n).filter(|&p| forbids_all(&[p])).map(|p| vec![p]).collect();
        let alone: Vec<bool> = (0..n).map(|p| forbids_all(&[p])).collect();
        for p in (0..n).filter(|&p| !alone[p]) {
            for q in (p + 1..n).filter(|&q| !alone[q]) {
                if forbids_all(&[p, q]) && boxes_overlap(&self.properties[p], &self.properties[q]) {
                    groups.push(vec![p, q]);
                }
            }
        }
        groups
    }

    /// Lowers, in each of `rows` rows of `outputs`, every action by `strength` × each
    /// property's indicator `g` at that row of `obs` (raw observations) where the property
    /// forbids it: the folded network's output layer, with `strength` in place of `M`.
    pub fn apply(&self, obs: &[f32], rows: usize, outputs: &mut [f32], strength: f32) {
        let (d, k) = (obs.len() / rows.max(1), outputs.len() / rows.max(1));
        for (x, y) in obs.chunks_exact(d).zip(outputs.chunks_exact_mut(k)) {
            for (p, units) in self.units.iter().enumerate() {
                let g = self.indicator(units, x);
                if g > 0.0 {
                    for (a, v) in y.iter_mut().enumerate() {
                        if self.shield.forbids(p, a) {
                            *v -= strength * g;
                        }
                    }
                }
            }
        }
    }

    /// `relu(1 − Σ relu(unit))` of one property's units at `x`.
    fn indicator(&self, units: &[MaskUnit], x: &[f32]) -> f32 {
        let outside: f32 = units
            .iter()
            .map(|u| (u.weight.iter().zip(x).map(|(w, v)| w * v).sum::<f32>() + u.bias).max(0.0))
            .sum();
        (1.0 - outside).max(0.0)
    }

    /// `net` with the masks folded in (module docs).
    ///
    /// # Errors
    /// On a network that is not ReLU hidden layers (at least one) with an identity output, of
    /// other dimensions than the masks', or whose outputs are unbounded over the boxes.
    pub fn fold(&self, net: &Network) -> Result<Network, RlError> {
        let layers = net.layers();
        let (hidden, output) = layers.split_at(layers.len() - 1);
        if hidden.is_empty() {
            return Err(invalid("folding a shield needs at least one hidden layer".into()));
        }
        if let Some(k) = hidden.iter().position(|l| l.activation != Activation::Relu) {
            return Err(invalid(format!(
                "layer {k} is {}: folding a shield needs ReLU hidden layers",
                hidden[k].activation.name()
            )));
        }
        if output[0].activation != Activation::Identity {
            return Err(invalid(format!(
                "the output layer is {}: folding a shield needs an identity output layer (a \
                 discrete policy's logits or Q-values)",
                output[0].activation.name()
            )));
        }
        for p in &self.properties {
            p.check_dims(net.inputs(), net.outputs())?;
        }
        let parameters = folded_parameters(net, &self.units);
        if parameters > vigil_nn::onnx::MAX_PARAMETERS as u128 {
            return Err(invalid(format!(
                "folding {} properties ({} mask units) into this {} network would make a \
                 network of {parameters} parameters ({:.1} GB), more than a model file may \
                 hold ({}): fold fewer properties",
                self.units.len(),
                self.units.iter().map(Vec::len).sum::<usize>(),
                net.shape_string(),
                parameters as f64 * 4e-9,
                vigil_nn::onnx::MAX_PARAMETERS
            )));
        }
        let penalty = mask_penalty(net, &self.properties)?;
        let folded = net.folded();
        let layers = build_layers(folded.layers(), &self.units, &self.shield, penalty)?;
        let mut result = Network::new(layers)?;
        result.metadata = net.metadata.clone();
        let names: Vec<&str> = self.properties.iter().map(|p| p.name.as_str()).collect();
        let note = format!(
            "the shield of {} folded in (vigil fold, band {}, mask {penalty})",
            names.join(", "),
            self.band
        );
        result.metadata.description = if net.metadata.description.is_empty() {
            note
        } else {
            format!("{}; {note}", net.metadata.description)
        };
        Ok(result)
    }
}

/// Whether the boxes of `p` and `q` share a point.
fn boxes_overlap(p: &Property, q: &Property) -> bool {
    let (a, b) = (p.input.bounds(), q.input.bounds());
    (0..a.lo().len()).all(|i| a.lo()[i].max(b.lo()[i]) <= a.hi()[i].min(b.hi()[i]))
}

/// How many weights and biases the folded network has (the shapes [`build_layers`] makes),
/// counted before anything is allocated: the indicator layer grows with properties × rows.
fn folded_parameters(net: &Network, units: &[Vec<MaskUnit>]) -> u128 {
    let rows = units.iter().map(Vec::len).sum::<usize>() as u128;
    let props = units.len() as u128;
    let layers = net.layers();
    let dense = |inputs: u128, outputs: u128| (inputs + 1) * outputs;
    let h = layers[0].outputs as u128;
    let mut total = dense(layers[0].inputs as u128, h + rows);
    let second = if layers.len() > 2 { layers[1].outputs as u128 } else { h };
    total += dense(h + rows, second + props);
    let rest = if layers.len() > 2 { &layers[2..] } else { &layers[1..] };
    for (k, layer) in rest.iter().enumerate() {
        let carried = if k + 1 == rest.len() { 0 } else { props };
        total += dense(layer.inputs as u128 + props, layer.outputs as u128 + carried);
    }
    total
}

/// The mask units of `p`'s input set: one per box bound inside `domain` and one per linear
/// constraint.
fn mask_units(p: &Property, domain: Option<(&[f32], &[f32])>, band: f64) -> Vec<MaskUnit> {
    let bounds = p.input.bounds();
    let (lo, hi) = (bounds.lo(), bounds.hi());
    let n = lo.len();
    let mut rows: Vec<(Vec<f64>, f64)> = Vec::new();
    for i in 0..n {
        let (d_lo, d_hi) =
            domain.map_or((f64::NEG_INFINITY, f64::INFINITY), |(l, h)| (l[i] as f64, h[i] as f64));
        let mut e = vec![0.0; n];
        if lo[i] > d_lo {
            e[i] = -1.0; // −x ≤ −lo
            rows.push((e.clone(), -lo[i]));
        }
        if hi[i] < d_hi {
            e[i] = 1.0;
            rows.push((e, hi[i]));
        }
    }
    rows.extend(p.input.constraints().iter().map(|h| (h.coeffs.clone(), h.rhs)));
    rows.into_iter()
        .map(|(a, b)| {
            let (min, max, _) =
                vigil_spec::Halfspace { coeffs: a.clone(), rhs: b }.range_over(lo, hi);
            // A row with no range over the box (a point in its direction) fades in over `band`
            // input units.
            let width = if max > min { band * (max - min) } else { band };
            MaskUnit {
                weight: a.iter().map(|v| (v / width) as f32).collect(),
                bias: (-b / width) as f32,
            }
        })
        .collect()
}

/// `M`: twice the largest output gap `y_a − y_b` over any property's box by interval bounds
/// (f32, a training-grade bound: the verifier proves the result), plus 1.
fn mask_penalty(net: &Network, properties: &[Property]) -> Result<f32, RlError> {
    let k = net.outputs();
    let mut spec = Vec::with_capacity(k * k * k);
    for a in 0..k {
        for b in (0..k).filter(|&b| b != a) {
            let mut row = vec![0.0f32; k];
            row[b] = 1.0; // lower bound of y_b − y_a = −(upper bound of y_a − y_b)
            row[a] = -1.0;
            spec.extend(row);
        }
    }
    let (mut lo, mut hi) = (Vec::new(), Vec::new());
    for p in properties {
        lo.extend(p.input.bounds().lo().iter().map(|&v| v as f32));
        hi.extend(p.input.bounds().hi().iter().map(|&v| v as f32));
    }
    let gap = if k < 2 {
        0.0
    } else {
        let mut tape = IntervalTape::default();
        let lower = net.spec_lower_bounds(
            &lo,
            &hi,
            properties.len(),
            &spec,
            SpecBound::Interval,
            &mut tape,
        )?;
        lower.iter().fold(0.0f32, |g, &l| g.max(-l))
    };
    if !gap.is_finite() {
        return Err(invalid(
            "the network's outputs are unbounded over the properties' boxes".into(),
        ));
    }
    Ok(2.0 * gap + 1.0)
}

/// The folded layers (module docs): `hidden` and `output` widened by the mask units, the
/// properties' indicators and the penalty on forbidden actions.
fn build_layers(
    layers: &[Dense],
    units: &[Vec<MaskUnit>],
    shield: &Shield,
    penalty: f32,
) -> Result<Vec<Dense>, RlError> {
    let rows: usize = units.iter().map(Vec::len).sum();
    let props = units.len();
    let relu = Activation::Relu;
    let first = &layers[0];
    // Layer 0: the policy's units, then one unit per row.
    let mut weight = first.weight.clone();
    let mut bias = first.bias.clone();
    for u in units.iter().flatten() {
        weight.extend(&u.weight);
        bias.push(u.bias);
    }
    let mut out = vec![Dense::new(first.inputs, first.outputs + rows, weight, bias, relu)?];
    // Layer 1: the policy's next layer (or a pass-through when the next one is the output),
    // then each property's g = relu(1 − Σ its rows' units).
    let second = if layers.len() > 2 {
        layers[1].clone()
    } else {
        let h = first.outputs;
        let identity = (0..h * h).map(|j| (j / h == j % h) as u8 as f32).collect();
        Dense::new(h, h, identity, vec![0.0; h], relu)?
    };
    let h = first.outputs;
    let mut weight = Vec::with_capacity((second.outputs + props) * (h + rows));
    for row in second.weight.chunks_exact(h) {
        weight.extend(row);
        weight.extend(std::iter::repeat_n(0.0, rows));
    }
    let mut start = 0;
    for u in units {
        weight.extend(std::iter::repeat_n(0.0, h));
        weight.extend((0..rows).map(|j| {
            if (start..start + u.len()).contains(&j) {
                -1.0
            } else {
                0.0
            }
        }));
        start += u.len();
    }
    let mut bias = second.bias.clone();
    bias.extend(std::iter::repeat_n(1.0, props));
    out.push(Dense::new(h + rows, second.outputs + props, weight, bias, relu)?);
    // Later hidden layers carry g; the output layer subtracts it from the forbidden actions.
    let rest = if layers.len() > 2 { &layers[2..] } else { &layers[1..] };
    for (k, layer) in rest.iter().enumerate() {
        let (i, o) = (layer.inputs, layer.outputs);
        let is_output = k + 1 == rest.len();
        let carried = if is_output { 0 } else { props };
        let mut weight = Vec::with_capacity((o + carried) * (i + props));
        for (a, row) in layer.weight.chunks_exact(i).enumerate() {
            weight.extend(row);
            weight.extend((0..props).map(|p| {
                if is_output && shield.forbids(p, a) {
                    -penalty
                } else {
                    0.0
                }
            }));
        }
        for p in 0..carried {
            weight.extend(std::iter::repeat_n(0.0, i));
            weight.extend((0..props).map(|q| (p == q) as u8 as f32));
        }
        let mut bias = layer.bias.clone();
        bias.extend(std::iter::repeat_n(0.0, carried));
        out.push(Dense::new(i + props, o + carried, weight, bias, layer.activation)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::argmax;
    use vigil_nn::{Normalization, Workspace};
    use vigil_spec::{BoxRegion, Halfspace, InputRegion, OutputRegion};

    fn uniform(rng: &mut impl rand_core::Rng) -> f64 {
        vigil_nn::rng::uniform01(rng)
    }

    /// A random ReLU network `inputs → hidden… → actions` with a normalisation.
    fn network(rng: &mut impl rand_core::Rng, sizes: &[usize]) -> Network {
        let n = sizes.len() - 1;
        let layers = (0..n)
            .map(|k| {
                let (i, o) = (sizes[k], sizes[k + 1]);
                let weight = (0..i * o).map(|_| (uniform(rng) * 2.0 - 1.0) as f32).collect();
                let bias = (0..o).map(|_| (uniform(rng) - 0.5) as f32).collect();
                let act = if k + 1 == n { Activation::Identity } else { Activation::Relu };
                Dense::new(i, o, weight, bias, act).unwrap()
            })
            .collect();
        let d = sizes[0];
        let norm = Normalization {
            mean: (0..d).map(|_| uniform(rng) as f32).collect(),
            std: (0..d).map(|_| 0.5 + uniform(rng) as f32).collect(),
        };
        Network::with_normalization(layers, Some(norm)).unwrap()
    }

    /// Random arg-max properties over sub-boxes of [0, 1]ⁿ (some cut by a linear constraint),
    /// each forbidding a random non-empty set of actions but never the last one, so that some
    /// action is always allowed.
    fn properties(rng: &mut impl rand_core::Rng, inputs: usize, actions: usize) -> Vec<Property> {
        (0..3)
            .map(|i| {
                let (lo, hi): (Vec<f64>, Vec<f64>) = (0..inputs)
                    .map(|_| {
                        if uniform(rng) < 0.5 {
                            (0.0, 1.0) // free: the whole domain
                        } else {
                            let (a, b) = (uniform(rng), uniform(rng));
                            (a.min(b), a.max(b) + 0.05)
                        }
                    })
                    .unzip();
                let bounds = BoxRegion::new(lo, hi).unwrap();
                let constraints = if i == 2 {
                    vec![Halfspace { coeffs: (0..inputs).map(|_| 1.0).collect(), rhs: 1.2 }]
                } else {
                    Vec::new()
                };
                let mut set: Vec<usize> = (0..actions - 1).filter(|_| uniform(rng) < 0.5).collect();
                if set.is_empty() {
                    set.push(i % (actions - 1));
                }
                Property::new(
                    format!("p{i}"),
                    InputRegion::new(bounds, constraints).unwrap(),
                    OutputRegion::argmax_in(actions, &set).unwrap(),
                )
            })
            .collect()
    }

    /// Inside the properties' sets the folded network picks what the shield picks from the
    /// network's outputs; outside every band its outputs are the network's.
    #[test]
    fn acts_as_the_shield_inside_and_as_the_network_outside() {
        let mut rng = crate::seeded_rng(5);
        let (inputs, actions) = (4, 5);
        let domain = (vec![0.0f32; inputs], vec![1.0f32; inputs]);
        let (mut inside, mut outside) = (0, 0);
        for case in 0..40 {
            let sizes: &[usize] = if case % 2 == 0 { &[4, 12, 10, 5] } else { &[4, 16, 5] };
            let net = network(&mut rng, sizes);
            let props = properties(&mut rng, inputs, actions);
            let band = 0.02;
            let folded = fold_shield(&net, &props, Some((&domain.0, &domain.1)), band).unwrap();
            assert_eq!(folded.normalization(), None);
            let mut shield = Shield::new(props.clone(), actions).unwrap();
            let (mut ws, mut ws2) = (Workspace::default(), Workspace::default());
            for _ in 0..200 {
                let x: Vec<f32> = (0..inputs).map(|_| uniform(&mut rng) as f32).collect();
                let y = net.forward_one(&x, &mut ws).unwrap().to_vec();
                let z = folded.forward_one(&x, &mut ws2).unwrap();
                let active = props.iter().filter(|p| p.input.contains(&x)).count();
                let in_band = props.iter().any(|p| !p.input.contains(&x) && near(p, &x, band));
                if active > 0 && !in_band {
                    let d = shield.decide(&x, &y);
                    // Skip near-ties among the least-forbidden actions, where the folded
                    // normalisation's rounding may pick the other one.
                    let count = |a: usize| {
                        (0..props.len())
                            .filter(|&p| props[p].input.contains(&x) && shield.forbids(p, a))
                            .count()
                    };
                    let fewest = (0..actions).map(count).min().unwrap();
                    let mut best: Vec<f32> =
                        (0..actions).filter(|&a| count(a) == fewest).map(|a| y[a]).collect();
                    best.sort_by(|a, b| b.total_cmp(a));
                    if best.len() == 1 || best[0] - best[1] > 1e-3 {
                        assert_eq!(argmax(z), d.action, "case {case} x {x:?} y {y:?} z {z:?}");
                        inside += 1;
                    }
                } else if active == 0 && !in_band {
                    for (a, b) in y.iter().zip(z) {
                        assert!((a - b).abs() <= 1e-4 * (1.0 + a.abs()), "{y:?} vs {z:?}");
                    }
                    outside += 1;
                }
            }
        }
        assert!(inside > 500 && outside > 500, "inside {inside}, outside {outside}");
    }

    /// Whether `x` lies within `band` of `p`'s set on every row: the sliver where the mask
    /// fades in (a superset, measured on the box bounds and the constraint rows).
    fn near(p: &Property, x: &[f32], band: f64) -> bool {
        let b = p.input.bounds();
        let box_near = (0..x.len()).all(|i| {
            let w = band * (b.hi()[i] - b.lo()[i]);
            (x[i] as f64) >= b.lo()[i] - w && (x[i] as f64) <= b.hi()[i] + w
        });
        let rows_near = p.input.constraints().iter().all(|h| {
            let (min, max, _) = h.range_over(b.lo(), b.hi());
            h.value(x) <= h.rhs + band * (max - min)
        });
        box_near && rows_near
    }

    /// What shielded training adds to the logits is what the folded network adds, everywhere
    /// (the bands included): the network's outputs plus `apply` with the fold's `M`.
    #[test]
    fn the_mask_applied_is_the_folded_network() {
        let mut rng = crate::seeded_rng(7);
        let (inputs, actions) = (4, 5);
        let domain = (vec![0.0f32; inputs], vec![1.0f32; inputs]);
        let (mut masked, mut ws) = (0, Workspace::default());
        for _ in 0..20 {
            let net = network(&mut rng, &[4, 12, 10, 5]);
            let props = properties(&mut rng, inputs, actions);
            // A wide band, so that many points fall in it.
            let mask = ShieldMask::new(&props, inputs, actions, Some((&domain.0, &domain.1)), 0.3)
                .unwrap();
            let folded = mask.fold(&net).unwrap();
            let m = mask_penalty(&net, &props).unwrap();
            let x: Vec<f32> = (0..200 * inputs).map(|_| uniform(&mut rng) as f32).collect();
            let mut expected = net.forward_batch(&x, 200, &mut ws).unwrap().to_vec();
            let raw = expected.clone();
            mask.apply(&x, 200, &mut expected, m);
            masked += expected.iter().zip(&raw).filter(|(e, r)| e != r).count();
            let got = folded.forward_batch(&x, 200, &mut ws).unwrap();
            for (e, g) in expected.iter().zip(got) {
                assert!((e - g).abs() <= 1e-3 * (1.0 + e.abs()), "{e} vs {g}");
            }
        }
        assert!(masked > 1000, "{masked}");
    }

    #[test]
    fn refuses_what_it_cannot_fold() {
        let mut rng = crate::seeded_rng(6);
        let net = network(&mut rng, &[4, 8, 8, 5]);
        let props = properties(&mut rng, 4, 5);
        let err = |r: Result<Network, RlError>| r.unwrap_err().to_string();
        assert!(err(fold_shield(&net, &props, None, 0.0)).contains("band must lie in (0, 1]"));
        assert!(err(fold_shield(&net, &props, None, f64::NAN)).contains("band"));
        assert!(err(fold_shield(&net, &[], None, 0.01)).contains("no property"));
        let wrong = properties(&mut rng, 3, 5);
        assert!(err(fold_shield(&net, &wrong, None, 0.01)).contains("has 3 inputs"));
        let near = Property::new(
            "steer",
            BoxRegion::new(vec![0.0; 4], vec![1.0; 4]).unwrap(),
            OutputRegion::near(&[5.0; 5], 0.1).unwrap(),
        );
        assert!(err(fold_shield(&net, &[near], None, 0.01)).contains("`steer` forbids no action"));
        let mut layers = net.layers().to_vec();
        layers[1].activation = Activation::Tanh;
        let tanh = Network::new(layers).unwrap();
        assert!(err(fold_shield(&tanh, &props, None, 0.01)).contains("layer 1 is tanh"));
        let layer = Dense::new(4, 5, vec![0.1; 20], vec![0.0; 5], Activation::Identity).unwrap();
        let linear = Network::new(vec![layer]).unwrap();
        assert!(err(fold_shield(&linear, &props, None, 0.01)).contains("hidden layer"));
    }
}
