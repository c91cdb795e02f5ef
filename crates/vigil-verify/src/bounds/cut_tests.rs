//! The polytope's cut of the first layer (`Problem::first_layer_cut`, on
//! `Constraints::max_linear`): sound at sampled points of box ∩ polytope, and exact for a unit
//! parallel to a constraint row.

use super::{Method, RowBounds, Scratch};
use crate::polytope::Place;
use crate::problem::Problem;
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_nn::rng::uniform01 as uniform;
use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{BoxRegion, Halfspace, InputRegion, OutputRegion, Property};

fn random_net(sizes: &[usize], rng: &mut Xoshiro256PlusPlus) -> Network {
    let mut layers = Vec::new();
    for k in 0..sizes.len() - 1 {
        let (i, o) = (sizes[k], sizes[k + 1]);
        let scale = 1.5 / (i as f64).sqrt();
        let w = (0..i * o).map(|_| ((2.0 * uniform(rng) - 1.0) * scale) as f32).collect();
        let b = (0..o).map(|_| ((2.0 * uniform(rng) - 1.0) * 0.3) as f32).collect();
        let act = if k + 2 == sizes.len() { Activation::Identity } else { Activation::Relu };
        layers.push(Dense::new(i, o, w, b, act).unwrap());
    }
    Network::new(layers).unwrap()
}

/// Random networks, boxes and constraint rows through the box's centre region: on boxes that
/// straddle the polytope the first-layer bounds and the rows' bounds (concrete and linear)
/// hold at every sampled point of box ∩ polytope, and the cut is often tighter than the box's
/// own bounds.
#[test]
fn the_cut_bounds_hold_on_the_polytope() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(31);
    let (mut straddling, mut tighter, mut checked) = (0, 0, 0);
    for case in 0..120u64 {
        let inputs = 2 + (case % 4) as usize;
        let net = random_net(&[inputs, 12, 10, 3], &mut rng);
        let lo: Vec<f64> = (0..inputs).map(|_| 2.0 * uniform(&mut rng) - 1.5).collect();
        let hi: Vec<f64> = lo.iter().map(|l| l + 0.1 + uniform(&mut rng)).collect();
        // One to three rows through a random point of the box, so that the polytope is not
        // empty and usually cuts the box.
        let rows: Vec<Halfspace> = (0..1 + (case % 3) as usize)
            .map(|_| {
                let a: Vec<f64> = (0..inputs).map(|_| 2.0 * uniform(&mut rng) - 1.0).collect();
                let p: Vec<f64> =
                    (0..inputs).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(&mut rng)).collect();
                let b = a.iter().zip(&p).map(|(x, y)| x * y).sum::<f64>() + 0.2 * uniform(&mut rng);
                Halfspace { coeffs: a, rhs: b }
            })
            .collect();
        let input = InputRegion::new(BoxRegion::new(lo.clone(), hi.clone()).unwrap(), rows.clone());
        let Ok(input) = input else { continue };
        let prop =
            Property::new("p", input, OutputRegion::argmax_is(3, (case % 3) as usize).unwrap());
        let Ok(p) = Problem::new(&net, &prop) else { continue };
        let (mut blo, mut bhi) = (p.root_lo.clone(), p.root_hi.clone());
        if p.constraints.tighten(&mut blo, &mut bhi) != Place::Straddles {
            continue;
        }
        straddling += 1;
        let (mut s, mut rb) = (Scratch::default(), RowBounds::default());
        p.bound_box(&blo, &bhi, Method::Linear, (case % 2) as usize, &mut s, &mut rb);
        assert_eq!(s.cut_lo.len(), 12, "case {case}: a straddling box gets a cut");
        let (pre_lo, pre_hi) = (s.pre_lo[0].clone(), s.pre_hi[0].clone());
        // The same box without the polytope: the cut only ever tightens.
        let plain = Property::new(
            "q",
            BoxRegion::new(lo.clone(), hi.clone()).unwrap(),
            OutputRegion::argmax_is(3, (case % 3) as usize).unwrap(),
        );
        let q = Problem::new(&net, &plain).unwrap();
        let (mut s2, mut rb2) = (Scratch::default(), RowBounds::default());
        q.bound_box(&blo, &bhi, Method::Linear, 0, &mut s2, &mut rb2);
        for j in 0..12 {
            assert!(pre_lo[j] >= s2.pre_lo[0][j] && pre_hi[j] <= s2.pre_hi[0][j], "case {case}");
            if pre_hi[j] < s2.pre_hi[0][j] - 1e-6 || pre_lo[j] > s2.pre_lo[0][j] + 1e-6 {
                tighter += 1;
            }
        }
        let (ctr, rad) = super::cube(&blo, &bhi);
        let f = inputs;
        let mut inside = 0;
        for _ in 0..4000 {
            let x: Vec<f64> =
                (0..f).map(|i| blo[i] + (bhi[i] - blo[i]) * uniform(&mut rng)).collect();
            if !rows
                .iter()
                .all(|r| r.coeffs.iter().zip(&x).map(|(a, v)| a * v).sum::<f64>() <= r.rhs)
            {
                continue;
            }
            inside += 1;
            let l0 = &net.layers()[0];
            for j in 0..12 {
                let z: f64 =
                    (0..f).map(|i| l0.row(j)[i] as f64 * x[i]).sum::<f64>() + l0.bias[j] as f64;
                assert!(
                    pre_lo[j] <= z + 1e-9 && z <= pre_hi[j] + 1e-9,
                    "case {case} unit {j}: {z} outside [{}, {}]",
                    pre_lo[j],
                    pre_hi[j]
                );
            }
            let g = p.rows_at(&x, None);
            for r in 0..p.rows() {
                let at = |fun: &[f64]| {
                    fun[f] + (0..f).map(|i| fun[i] * (x[i] - ctr[i]) / rad[i]).sum::<f64>()
                };
                let (lf, hf) = (
                    &rb.lo_fn[r * (f + 1)..(r + 1) * (f + 1)],
                    &rb.hi_fn[r * (f + 1)..(r + 1) * (f + 1)],
                );
                assert!(rb.lo[r] <= g[r] + 1e-9 && g[r] <= rb.hi[r] + 1e-9, "case {case} row {r}");
                assert!(at(lf) <= g[r] + 1e-9 && g[r] <= at(hf) + 1e-9, "case {case} row {r}");
            }
        }
        checked += usize::from(inside > 0);
    }
    assert!(straddling > 40 && checked > 40, "too few straddling boxes: {straddling}, {checked}");
    assert!(tighter > 20, "the cut never tightened anything: {tighter}");
}

/// A first-layer unit parallel to a constraint row, `relu(k·(a·x − b) − m)`, is seen to be
/// inactive on the polytope: stable when `m > 0` (its upper bound ≤ 0), within rounding of 0
/// when `m = 0`; without the constraint it is active over much of the box.
#[test]
fn a_unit_parallel_to_a_constraint_row_is_stable() {
    // x0 − x1 ≤ −0.1 on [0, 0.3] × [0, 1] (closer_left's shape), units 10·(x0 − x1 + 0.1) − m.
    let a = [1.0, -1.0];
    let b = -0.1;
    for m in [0.0f32, 0.01] {
        let w = vec![10.0, -10.0, -10.0, 10.0];
        let bias = vec![1.0 - m, -1.0];
        let l0 = Dense::new(2, 2, w, bias, Activation::Relu).unwrap();
        let l1 = Dense::new(2, 2, vec![-1.0, 0.0, 0.0, 1.0], vec![0.5, 0.0], Activation::Identity);
        let net = Network::new(vec![l0, l1.unwrap()]).unwrap();
        let square = BoxRegion::new(vec![0.0, 0.0], vec![0.3, 1.0]).unwrap();
        let row = Halfspace { coeffs: a.to_vec(), rhs: b };
        let input = InputRegion::new(square, vec![row]).unwrap();
        let prop = Property::new("p", input, OutputRegion::argmax_is(2, 1).unwrap());
        let p = Problem::new(&net, &prop).unwrap();
        let (mut lo, mut hi) = (p.root_lo.clone(), p.root_hi.clone());
        assert_eq!(p.constraints.tighten(&mut lo, &mut hi), Place::Straddles);
        let (mut s, mut rb) = (Scratch::default(), RowBounds::default());
        for method in [Method::Interval, Method::Linear] {
            p.bound_box(&lo, &hi, method, 0, &mut s, &mut rb);
            let (l, u) = (s.pre_lo[0][0], s.pre_hi[0][0]);
            if m > 0.0 {
                assert!(u <= 0.0, "{method:?} m = {m}: [{l}, {u}] is not stable");
            } else {
                assert!(u <= 1e-6, "{method:?}: [{l}, {u}]");
            }
            // Its mirror −10·(x0 − x1 + 0.1) ≥ 0 on the polytope: active, lower bound ≥ −ε.
            assert!(s.pre_lo[0][1] >= -1e-6, "{method:?}: {}", s.pre_lo[0][1]);
            // Output 0 = 0.5 − unit ≥ 0.5 − ε on the polytope: its lower bound sees it.
            assert!(rb.lo.iter().all(|v| v.is_finite()));
        }
        // The same (tightened, x1 ≥ 0.1) box without the constraint: the unit reaches
        // 10·(0.3 − 0.1 + 0.1) − m ≈ 3 there.
        let plain = Property::new(
            "q",
            BoxRegion::new(vec![0.0, 0.0], vec![0.3, 1.0]).unwrap(),
            OutputRegion::argmax_is(2, 1).unwrap(),
        );
        let q = Problem::new(&net, &plain).unwrap();
        q.bound_box(&lo, &hi, Method::Linear, 0, &mut s, &mut rb);
        assert!(s.pre_hi[0][0] > 1.0, "{}", s.pre_hi[0][0]);
    }
}
