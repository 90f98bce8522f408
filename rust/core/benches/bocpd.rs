//! Criterion benchmarks of BOCPD throughput: exact, default (pruned) and capped modes at the
//! dimensions the issue names. The Python table (`benches/bench_bocpd.py`) adds the PyPI
//! `changepoint` package beside these on the same series.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use manigraph_core::bocpd::{Bocpd, BocpdOptions, NiwModel, NiwPrior};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

/// Piecewise-constant means (a new level every 100 frames) plus unit-free noise, standardised scale.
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

fn bench_modes(c: &mut Criterion) {
    let mut group = c.benchmark_group("bocpd");
    group.sample_size(10);
    for &d in &[1usize, 6, 26, 50] {
        let modes: [(&str, BocpdOptions, usize); 3] = [
            ("default", BocpdOptions::default(), 20_000),
            (
                "top400",
                BocpdOptions {
                    prune_below: 0.0,
                    max_run_lengths: Some(400),
                    ..BocpdOptions::default()
                },
                1_000,
            ),
            (
                "exact",
                BocpdOptions {
                    exact: true,
                    ..BocpdOptions::default()
                },
                400,
            ),
        ];
        for (name, options, rows) in modes {
            let data = series(rows, d, 7);
            let model = NiwModel::new(NiwPrior::default_for(d).unwrap());
            let mut det = Bocpd::new(model, options).unwrap();
            group.throughput(Throughput::Elements(rows as u64));
            group.bench_with_input(BenchmarkId::new(name, d), &data, |b, data| {
                b.iter(|| det.run(data).unwrap())
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_modes);
criterion_main!(benches);
