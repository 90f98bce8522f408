//! A profiling harness: one BOCPD configuration on a seeded piecewise series, for `perf record`.
//! `cargo run --release --example profile_one -p manigraph-core -- D MODE ROWS [REPEATS]` with MODE one of
//! default, exact, top40, top100, top400.
use manigraph_core::bocpd::*;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d: usize = a[1].parse().unwrap();
    let rows: usize = a[3].parse().unwrap();
    let opt = match a[2].as_str() {
        "exact" => BocpdOptions {
            exact: true,
            ..Default::default()
        },
        "top400" => BocpdOptions {
            prune_below: 0.0,
            max_run_lengths: Some(400),
            ..Default::default()
        },
        "top40" => BocpdOptions {
            prune_below: 0.0,
            max_run_lengths: Some(40),
            ..Default::default()
        },
        "top100" => BocpdOptions {
            prune_below: 0.0,
            max_run_lengths: Some(100),
            ..Default::default()
        },
        _ => BocpdOptions::default(),
    };
    let mut rng = StdRng::seed_from_u64(7);
    let n = Normal::new(0.0, 1.0).unwrap();
    let mut data = Vec::new();
    let mut m: Vec<f64> = (0..d).map(|_| n.sample(&mut rng)).collect();
    for t in 0..rows {
        if t % 100 == 0 {
            m = (0..d).map(|_| n.sample(&mut rng)).collect();
        }
        data.extend(m.iter().map(|v| v + 0.2 * n.sample(&mut rng)));
    }
    let mut det = Bocpd::new(NiwModel::new(NiwPrior::default_for(d).unwrap()), opt).unwrap();
    let repeats: usize = a.get(4).map_or(1, |r| r.parse().unwrap());
    for _ in 0..repeats {
        let t0 = std::time::Instant::now();
        let s = det.run(&data).unwrap();
        println!(
            "{} samples/s kept {}",
            rows as f64 / t0.elapsed().as_secs_f64(),
            s.mean_run_lengths
        );
    }
}
