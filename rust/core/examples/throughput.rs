//! Prints BOCPD samples/s for the modes of the benchmark, for a quick look without criterion.
use manigraph_core::bocpd::*;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use std::time::Instant;
fn series(rows: usize, d: usize, seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.2).unwrap();
    let level = Normal::new(0.0, 1.0).unwrap();
    let mut means: Vec<f64> = (0..d).map(|_| level.sample(&mut rng)).collect();
    let mut out = Vec::with_capacity(rows * d);
    for t in 0..rows {
        if t % 100 == 0 {
            means = (0..d).map(|_| level.sample(&mut rng)).collect();
        }
        out.extend(means.iter().map(|m| m + noise.sample(&mut rng)));
    }
    out
}
fn main() {
    for d in [1usize, 6, 26, 50] {
        for (name, opt, rows) in [
            ("default", BocpdOptions::default(), 50000usize),
            (
                "top400",
                BocpdOptions {
                    prune_below: 0.0,
                    max_run_lengths: Some(400),
                    ..Default::default()
                },
                2000,
            ),
            (
                "exact",
                BocpdOptions {
                    exact: true,
                    ..Default::default()
                },
                400,
            ),
        ] {
            let data = series(rows, d, 7);
            let mut det =
                Bocpd::new(NiwModel::new(NiwPrior::default_for(d).unwrap()), opt).unwrap();
            let t0 = Instant::now();
            let s = det.run(&data).unwrap();
            let dt = t0.elapsed().as_secs_f64();
            println!(
                "d={d:3} {name:8} {:12.0} samples/s  kept {:.2}  cps {}",
                rows as f64 / dt,
                s.mean_run_lengths,
                s.changepoints.len()
            );
        }
    }
}
