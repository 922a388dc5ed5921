//! Property tests of the autodiff engine: gradient checks over random shapes, conv geometries
//! and segment index vectors (including repeated and empty segments), plus forward laws.

use std::sync::Arc;

use mmdegat::autodiff::checks::Gen;
use mmdegat::autodiff::{GradCheck, Indices, Tape, Tensor};
use proptest::prelude::*;

/// A shape of rank 0..=3 and a second shape broadcastable against it: each axis of the
/// second is either the same length or 1, and some leading axes may be dropped.
fn broadcast_pair() -> impl Strategy<Value = (Vec<usize>, Vec<usize>)> {
    prop::collection::vec(1usize..4, 0..=3)
        .prop_flat_map(|a| {
            let n = a.len();
            (Just(a), prop::collection::vec(any::<bool>(), n), 0..=n)
        })
        .prop_map(|(a, ones, drop)| {
            let b: Vec<usize> = a.iter().zip(&ones).map(|(&d, &one)| if one { 1 } else { d }).skip(drop).collect();
            (a, b)
        })
}

fn grad_ok(
    f: impl Fn(&mut Tape<f64>, &[mmdegat::autodiff::Var]) -> mmdegat::autodiff::Result<mmdegat::autodiff::Var>,
    inputs: &[Tensor<f64>],
) -> Result<(), TestCaseError> {
    let report = GradCheck::default().run(f, inputs).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert!(report.passed(), "{}", report);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn broadcasting_binary_ops_have_correct_gradients((sa, sb) in broadcast_pair(), swap in any::<bool>(), seed in 0u64..1000) {
        let (sa, sb) = if swap { (sb, sa) } else { (sa, sb) };
        let mut g = Gen::new(seed);
        let (a, b) = (g.uniform(&sa, -1.0, 1.0), g.uniform(&sb, -1.0, 1.0));
        let bpos = g.signed(&sb, 0.5, 2.0);
        grad_ok(|t, v| t.add(v[0], v[1]), &[a.clone(), b.clone()])?;
        grad_ok(|t, v| t.sub(v[0], v[1]), &[a.clone(), b.clone()])?;
        grad_ok(|t, v| t.mul(v[0], v[1]), &[a.clone(), b])?;
        grad_ok(|t, v| t.div(v[0], v[1]), &[a, bpos])?;
    }

    #[test]
    fn conv2d_has_correct_gradients_for_any_geometry(
        b in 1usize..3, c in 1usize..3, h in 1usize..8, w in 1usize..8, o in 1usize..3,
        k in 1usize..5, s in 1usize..4, p in 0usize..3, with_bias in any::<bool>(), seed in 0u64..1000,
    ) {
        prop_assume!(h + 2 * p >= k && w + 2 * p >= k);
        let mut g = Gen::new(seed);
        let mut inputs = vec![g.uniform(&[b, c, h, w], -1.0, 1.0), g.uniform(&[o, c, k, k], -1.0, 1.0)];
        if with_bias {
            inputs.push(g.uniform(&[o], -1.0, 1.0));
        }
        grad_ok(|t, v| t.conv2d(v[0], v[1], v.get(2).copied(), s, p), &inputs)?;
    }

    #[test]
    fn segment_ops_have_correct_gradients(
        ids in prop::collection::vec(0usize..6, 1..12), cols in 1usize..4, extra in 0usize..3, seed in 0u64..1000,
    ) {
        // `extra` segments beyond the largest id are always empty; ids repeat freely.
        let num = ids.iter().max().unwrap() + 1 + extra;
        let idx: Indices = Arc::from(ids.clone());
        let mut g = Gen::new(seed);
        let x = g.uniform(&[ids.len(), cols], -2.0, 2.0);
        let (i1, i2) = (idx.clone(), idx.clone());
        grad_ok(move |t, v| t.segment_softmax(v[0], &i1, num), std::slice::from_ref(&x))?;
        grad_ok(move |t, v| t.scatter_add(v[0], &i2, num), std::slice::from_ref(&x))?;
        let rows = g.uniform(&[num, cols], -1.0, 1.0);
        grad_ok(move |t, v| t.index_select(v[0], &idx), &[rows])?;
    }

    #[test]
    fn segment_softmax_is_a_distribution_per_nonempty_segment(ids in prop::collection::vec(0usize..5, 1..20), seed in 0u64..1000) {
        let num = 5;
        let x = Gen::new(seed).uniform(&[ids.len(), 3], -50.0, 50.0);
        let mut t = Tape::<f64>::inference();
        let xi = t.constant(x);
        let y = t.segment_softmax(xi, &Arc::from(ids.clone()), num).unwrap();
        let v = t.value(y);
        for seg in 0..num {
            for col in 0..3 {
                let members: Vec<usize> = (0..ids.len()).filter(|&e| ids[e] == seg).collect();
                if !members.is_empty() {
                    let s: f64 = members.iter().map(|&e| v[[e, col]]).sum();
                    prop_assert!((s - 1.0).abs() < 1e-12);
                }
            }
        }
    }
}
