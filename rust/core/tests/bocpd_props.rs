//! Properties of the detector: a normalised posterior, pruning that agrees with the exact
//! recursion, changepoints recovered on piecewise signals, and no NaN on extreme data.

use manigraph_core::Error;
use manigraph_core::bocpd::{
    Bocpd, BocpdOptions, DecisionRule, FrameLanes, NiwModel, NiwPrior, NormalGammaModel,
    NormalGammaPrior,
};
use manigraph_core::special::ln_gamma;
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

fn piecewise(
    d: usize,
    lengths: &[usize],
    jump: f64,
    noise: f64,
    seed: u64,
) -> (Vec<f64>, Vec<usize>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let n = Normal::new(0.0, 1.0).unwrap();
    let mut data = Vec::new();
    let mut starts = Vec::new();
    let mut level: Vec<f64> = (0..d).map(|_| n.sample(&mut rng)).collect();
    let mut t = 0;
    for (i, &len) in lengths.iter().enumerate() {
        if i > 0 {
            starts.push(t);
            for l in level.iter_mut() {
                *l += jump * if n.sample(&mut rng) > 0.0 { 1.0 } else { -1.0 };
            }
        }
        for _ in 0..len {
            data.extend(level.iter().map(|m| m + noise * n.sample(&mut rng)));
        }
        t += len;
    }
    (data, starts)
}

fn niw(d: usize, options: BocpdOptions) -> Bocpd<NiwModel> {
    Bocpd::new(NiwModel::new(NiwPrior::default_for(d).unwrap()), options).unwrap()
}

/// A direct O(d^3) evaluation of the NIW predictive, to check the fused rank-one kernel.
fn naive_log_predictive(prior: &NiwPrior, run: &[&[f64]], x: &[f64]) -> f64 {
    let d = prior.dim();
    let n = run.len() as f64;
    let kappa = prior.kappa() + n;
    let nu = prior.dof() + n;
    let mut mean: Vec<f64> = prior.mean().to_vec();
    let mut scale = prior.scale().to_vec();
    let mut count = prior.kappa();
    for obs in run {
        let w: Vec<f64> = (0..d).map(|i| obs[i] - mean[i]).collect();
        for i in 0..d {
            for j in 0..d {
                scale[i * d + j] += count / (count + 1.0) * w[i] * w[j];
            }
        }
        for i in 0..d {
            mean[i] += w[i] / (count + 1.0);
        }
        count += 1.0;
    }
    let v = nu - d as f64 + 1.0;
    let c = (kappa + 1.0) / (kappa * v);
    // Cholesky of c * scale.
    let mut l = vec![0.0; d * d];
    for j in 0..d {
        let mut s = c * scale[j * d + j];
        for k in 0..j {
            s -= l[j * d + k] * l[j * d + k];
        }
        l[j * d + j] = s.sqrt();
        for i in j + 1..d {
            let mut s = c * scale[i * d + j];
            for k in 0..j {
                s -= l[i * d + k] * l[j * d + k];
            }
            l[i * d + j] = s / l[j * d + j];
        }
    }
    let mut z: Vec<f64> = (0..d).map(|i| x[i] - mean[i]).collect();
    for i in 0..d {
        for k in 0..i {
            z[i] -= l[i * d + k] * z[k];
        }
        z[i] /= l[i * d + i];
    }
    let q: f64 = z.iter().map(|v| v * v).sum();
    let logdet: f64 = (0..d).map(|i| 2.0 * l[i * d + i].ln()).sum();
    let df = d as f64;
    ln_gamma(0.5 * (v + df))
        - ln_gamma(0.5 * v)
        - 0.5 * df * (v * std::f64::consts::PI).ln()
        - 0.5 * logdet
        - 0.5 * (v + df) * (q / v).ln_1p()
}

/// A block of the model's layout with every lane at the prior.
fn prior_block(model: &NiwModel) -> Vec<manigraph_core::bocpd::Lanes> {
    use manigraph_core::bocpd::{ConjugateModel, LANES, Lanes};
    let mut block = vec![Lanes::ZERO; model.block_len()];
    for lane in 0..LANES {
        model.write_prior(&mut block, lane);
    }
    block
}

/// Two runs of `model` through 30 frames against the direct O(d^3) predictive: one in lane 0
/// from the first frame, one in lane `second` from the next, each starting over from the prior
/// inside its first pass; `tol` is the tolerance at a given predictive.
fn two_runs_match_naive(
    model: &mut NiwModel,
    prior: &NiwPrior,
    second: usize,
    tol: fn(f64) -> f64,
) {
    use manigraph_core::bocpd::{ConjugateModel, LANES};
    let d = prior.dim();
    let (data, _) = piecewise(d, &[30], 0.0, 1.0, 3);
    let rows: Vec<&[f64]> = data.chunks(d).collect();
    let mut block = prior_block(model);
    let mut out = [[0.0; LANES]];
    for n in 0..rows.len() {
        let mut counts = [None; LANES];
        counts[0] = Some(n);
        if n >= 1 {
            counts[second] = Some(n - 1);
        }
        let fresh = match n {
            0 => Some(0),
            1 => Some(second),
            _ => None,
        };
        let frame = FrameLanes { counts, fresh };
        model.predict_and_absorb(&mut block, &[frame], rows[n], &mut out);
        let naive = naive_log_predictive(prior, &rows[..n], rows[n]);
        assert!(
            (out[0][0] - naive).abs() < tol(naive),
            "d {d}, n {n}: {} vs {naive}",
            out[0][0]
        );
        if n >= 1 {
            let naive = naive_log_predictive(prior, &rows[1..n], rows[n]);
            assert!(
                (out[0][second] - naive).abs() < tol(naive),
                "d {d}, lane {second}, n {n}"
            );
        }
    }
}

#[test]
fn fused_kernel_matches_naive_predictive() {
    let d = 4;
    let mut scale = vec![0.0; d * d];
    for i in 0..d {
        for j in 0..d {
            scale[i * d + j] = if i == j { 1.5 } else { 0.2 };
        }
    }
    let prior = NiwPrior::new(vec![0.1, -0.2, 0.0, 0.3], 0.7, 7.5, scale).unwrap();
    two_runs_match_naive(&mut NiwModel::new(prior.clone()), &prior, 1, |_| 1e-9);
}

/// A prior with correlated channels and a non-zero mean, so that whitening is a real solve.
fn correlated_prior(d: usize) -> NiwPrior {
    let mut scale = vec![0.0; d * d];
    for i in 0..d {
        for j in 0..d {
            let gap = i.abs_diff(j) as f64;
            scale[i * d + j] = if i == j {
                1.0 + 0.05 * i as f64
            } else {
                0.3 / (1.0 + gap)
            };
        }
    }
    let mean = (0..d).map(|i| 0.1 * (i % 3) as f64 - 0.1).collect();
    NiwPrior::new(mean, 0.4, 2.0 * d as f64 + 2.0, scale).unwrap()
}

/// The per-run layout a pruning detector uses from 16 dimensions on (young runs in whitened
/// low rank, promoted at 8 observations into a factor of their own, rows in registers up to
/// 64 dimensions and in memory beyond) gives the exact predictive: two runs, one restarting
/// inside a pass, through 30 frames, against the direct O(d^3) evaluation.
#[test]
fn per_run_layout_matches_naive_predictive() {
    use manigraph_core::bocpd::ConjugateModel;
    for prior in [
        correlated_prior(17),
        NiwPrior::default_for(40).unwrap(),
        correlated_prior(70),
    ] {
        let mut model = NiwModel::new(prior.clone());
        model.expect_few_runs(true);
        two_runs_match_naive(&mut model, &prior, 5, |naive| 1e-9 * naive.abs().max(1.0));
    }
}

/// Default mode (the per-run layout) and the lane layout under the same pruning (a cap that
/// never binds keeps the lanes) give the same posterior at every step, and the same
/// segmentation, through changes that keep several runs mature at once.
#[test]
fn per_run_layout_agrees_with_the_lane_layout() {
    for (d, prior) in [
        (20, correlated_prior(20)),
        (50, NiwPrior::default_for(50).unwrap()),
        (70, NiwPrior::default_for(70).unwrap()),
    ] {
        let (data, _) = piecewise(d, &[40, 9, 30, 60, 12, 50], 0.6, 0.3, 17);
        let lanes_too = BocpdOptions {
            max_run_lengths: Some(1_000_000),
            ..Default::default()
        };
        assert!(BocpdOptions::default().keeps_few_runs() && !lanes_too.keeps_few_runs());
        let mut per_run =
            Bocpd::new(NiwModel::new(prior.clone()), BocpdOptions::default()).unwrap();
        let mut lanes = Bocpd::new(NiwModel::new(prior.clone()), lanes_too).unwrap();
        let mut most = 0;
        for (t, x) in data.chunks(d).enumerate() {
            let (a, b) = (per_run.update(x).unwrap(), lanes.update(x).unwrap());
            assert_eq!(a.changepoint, b.changepoint, "d {d}, frame {t}");
            assert_eq!(a.map_run_length, b.map_run_length, "d {d}, frame {t}");
            let (pa, pb) = (
                per_run.run_length_distribution(),
                lanes.run_length_distribution(),
            );
            assert_eq!(pa.len(), pb.len(), "d {d}, frame {t}");
            for ((ra, ma), (rb, mb)) in pa.iter().zip(&pb) {
                assert_eq!(ra, rb, "d {d}, frame {t}");
                assert!(
                    (ma - mb).abs() < 1e-9,
                    "d {d}, frame {t}, r {ra}: {ma} vs {mb}"
                );
            }
            most = most.max(pa.iter().filter(|(r, _)| *r >= 8).count());
        }
        assert!(most >= 2, "d {d}: the series never kept two promoted runs");
        let (sa, sb) = (per_run.run(&data).unwrap(), lanes.run(&data).unwrap());
        assert_eq!(sa.changepoints, sb.changepoints, "d {d}");
        assert!(!sa.changepoints.is_empty(), "d {d}");
    }
}

#[test]
fn recovers_mean_changes_at_d50_without_false_positives() {
    let (data, truth) = piecewise(50, &[120, 80, 150, 60, 100], 0.5, 0.3, 11);
    let seg = niw(50, BocpdOptions::default()).run(&data).unwrap();
    assert_eq!(
        seg.changepoints.len(),
        truth.len(),
        "{:?} vs {truth:?}",
        seg.changepoints
    );
    for (c, t) in seg.changepoints.iter().zip(&truth) {
        assert!(c.abs_diff(*t) <= 5, "{c} vs {t}");
    }
    // A stationary series at d = 50 must not fire.
    let (flat, _) = piecewise(50, &[600], 0.0, 0.3, 12);
    assert!(
        niw(50, BocpdOptions::default())
            .run(&flat)
            .unwrap()
            .changepoints
            .is_empty()
    );
}

#[test]
fn map_rule_recovers_the_same_changes() {
    let (data, truth) = piecewise(6, &[100, 90, 120], 1.0, 0.2, 5);
    let options = BocpdOptions {
        rule: DecisionRule::MapRunLength,
        ..BocpdOptions::default()
    };
    let seg = niw(6, options).run(&data).unwrap();
    assert_eq!(seg.changepoints.len(), 2, "{:?}", seg.changepoints);
    for (c, t) in seg.changepoints.iter().zip(&truth) {
        assert!(c.abs_diff(*t) <= 5);
    }
}

#[test]
fn extreme_spike_keeps_posterior_finite() {
    let (mut data, _) = piecewise(50, &[200], 0.0, 0.3, 2);
    for v in &mut data[100 * 50..101 * 50] {
        *v += 100.0 * 0.3;
    }
    let det = niw(50, BocpdOptions::default());
    let post = det.run_length_posterior(&data).unwrap();
    let rows = data.len() / 50;
    for t in 0..rows {
        let row = &post[t * rows..(t + 1) * rows];
        assert!(row.iter().all(|p| p.is_finite()));
        assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
    let seg = niw(50, BocpdOptions::default()).run(&data).unwrap();
    assert!(seg.changepoint_probability.iter().all(|p| p.is_finite()));
}

#[test]
fn bad_frames_are_rejected_with_their_position() {
    let mut det = niw(3, BocpdOptions::default());
    assert!(matches!(det.update(&[0.0, 1.0]), Err(Error::Shape { .. })));
    assert!(matches!(
        det.run(&[0.0, 1.0, 2.0, 0.0, f64::INFINITY, 1.0]),
        Err(Error::NonFinite { row: 1, col: 1, .. })
    ));
    assert!(matches!(det.run(&[]), Err(Error::Empty { .. })));
    assert!(matches!(
        Bocpd::new(
            NiwModel::new(NiwPrior::default_for(3).unwrap()),
            BocpdOptions {
                hazard: 1.0,
                ..BocpdOptions::default()
            }
        ),
        Err(Error::InvalidParameter { .. })
    ));
}

#[test]
fn diagonal_model_segments_too() {
    let (data, truth) = piecewise(26, &[100, 100, 100], 0.6, 0.3, 9);
    let model = NormalGammaModel::new(NormalGammaPrior::default_for(26).unwrap());
    let seg = Bocpd::new(model, BocpdOptions::default())
        .unwrap()
        .run(&data)
        .unwrap();
    assert_eq!(seg.changepoints.len(), 2, "{:?}", seg.changepoints);
    for (c, t) in seg.changepoints.iter().zip(&truth) {
        assert!(c.abs_diff(*t) <= 5);
    }
}

/// `run` absorbs a series in chunks of frames that pass each block together; frame-by-frame
/// `update` must give bit for bit the same posterior, in every pruning mode (the capped one
/// keeps enough blocks in use for whole chunks).
#[test]
fn chunked_run_equals_frame_by_frame_updates() {
    let (data, _) = piecewise(6, &[60, 70, 50, 40], 2.0, 0.3, 5);
    let modes = [
        BocpdOptions::default(),
        BocpdOptions {
            exact: true,
            ..Default::default()
        },
        BocpdOptions {
            prune_below: 0.0,
            max_run_lengths: Some(40),
            ..Default::default()
        },
    ];
    for options in modes {
        let mut offline = niw(6, options.clone());
        let seg = offline.run(&data).unwrap();
        let mut online = niw(6, options.clone());
        let (mut map, mut found) = (Vec::new(), Vec::new());
        for x in data.chunks(6) {
            let step = online.update(x).unwrap();
            map.push(step.map_run_length);
            found.extend(step.changepoint);
        }
        assert_eq!(seg.map_run_length, map, "{options:?}");
        assert_eq!(seg.changepoints, found, "{options:?}");
        let (a, b) = (
            offline.run_length_distribution(),
            online.run_length_distribution(),
        );
        assert_eq!(a.len(), b.len(), "{options:?}");
        for ((ra, pa), (rb, pb)) in a.iter().zip(&b) {
            assert_eq!((ra, pa.to_bits()), (rb, pb.to_bits()), "{options:?}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn posterior_rows_sum_to_one(d in 1usize..5, seed in 0u64..1000, l1 in 5usize..40, l2 in 5usize..40) {
        let (data, _) = piecewise(d, &[l1, l2], 2.0, 0.5, seed);
        let post = niw(d, BocpdOptions::default()).run_length_posterior(&data).unwrap();
        let rows = l1 + l2;
        for t in 0..rows {
            let row = &post[t * rows..(t + 1) * rows];
            prop_assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            prop_assert!(row[t + 1..].iter().all(|p| *p == 0.0));
        }
    }

    #[test]
    fn pruned_agrees_with_exact(d in 1usize..8, seed in 0u64..1000) {
        let (data, _) = piecewise(d, &[60, 50, 70], 1.5, 0.3, seed);
        let exact = niw(d, BocpdOptions { exact: true, ..BocpdOptions::default() }).run(&data).unwrap();
        let pruned = niw(d, BocpdOptions::default()).run(&data).unwrap();
        prop_assert_eq!(&exact.changepoints, &pruned.changepoints);
        prop_assert_eq!(&exact.map_run_length, &pruned.map_run_length);
        // A run pruned below `prune_below` cannot come back, so a frame whose run the exact
        // posterior only ever rated at a few 1e-4 may read 0 when pruned; where it matters,
        // the two agree.
        for (a, b) in exact.changepoint_probability.iter().zip(&pruned.changepoint_probability) {
            if *a >= 1e-2 {
                prop_assert!((a - b).abs() < 1e-4, "{a} vs {b}");
            }
        }
    }

    // Every true change is found within +-5 frames. A Bayesian detector can rate a rare noise
    // excursion as a change (e.g. d = 3, seed 897: one at frame 12), so one extra changepoint is
    // tolerated here; the fixed-seed tests elsewhere demand none.
    #[test]
    fn changepoints_recovered_within_five(d in 1usize..10, seed in 0u64..1000,
                                          l1 in 40usize..120, l2 in 40usize..120, l3 in 40usize..120) {
        let (data, truth) = piecewise(d, &[l1, l2, l3], 2.0, 0.25, seed);
        let seg = niw(d, BocpdOptions::default()).run(&data).unwrap();
        for t in &truth {
            prop_assert!(seg.changepoints.iter().any(|c| c.abs_diff(*t) <= 5),
                         "{t} missed: {:?}", seg.changepoints);
        }
        prop_assert!(seg.changepoints.len() <= truth.len() + 1, "{:?} vs {:?}", seg.changepoints, truth);
    }

    #[test]
    fn online_and_offline_agree(seed in 0u64..1000) {
        let (data, _) = piecewise(3, &[50, 50], 2.0, 0.3, seed);
        let mut online = niw(3, BocpdOptions::default());
        let mut found = Vec::new();
        for x in data.chunks(3) {
            found.extend(online.update(x).unwrap().changepoint);
        }
        let offline = niw(3, BocpdOptions::default()).run(&data).unwrap();
        prop_assert_eq!(found, offline.changepoints);
    }
}
