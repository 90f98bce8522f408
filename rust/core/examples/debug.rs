use manigraph_core::bocpd::*;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
fn piecewise(d: usize, lengths: &[usize], jump: f64, noise: f64, seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let n = Normal::new(0.0, 1.0).unwrap();
    let mut data = Vec::new();
    let mut level: Vec<f64> = (0..d).map(|_| n.sample(&mut rng)).collect();
    for (i, &len) in lengths.iter().enumerate() {
        if i > 0 {
            for l in level.iter_mut() {
                *l += jump * if n.sample(&mut rng) > 0.0 { 1.0 } else { -1.0 };
            }
        }
        for _ in 0..len {
            data.extend(level.iter().map(|m| m + noise * n.sample(&mut rng)));
        }
    }
    data
}
fn main() {
    let data = piecewise(50, &[120, 80, 150, 60, 100], 0.5, 0.3, 11);
    let mut det = Bocpd::new(
        NiwModel::new(NiwPrior::default_for(50).unwrap()),
        BocpdOptions {
            exact: true,
            ..Default::default()
        },
    )
    .unwrap();
    for (t, x) in data.chunks(50).enumerate() {
        det.update(x).unwrap();
        if (405..416).contains(&t) || (118..124).contains(&t) {
            let dist = det.run_length_distribution();
            let m = |start: usize| {
                dist.iter()
                    .find(|(r, _)| t >= start && *r == t - start)
                    .map(|x| x.1)
                    .unwrap_or(0.0)
            };
            println!(
                "t={t} m410={:e} m120={:e} map={:?}",
                m(410),
                m(120),
                dist.iter().max_by(|a, b| a.1.total_cmp(&b.1))
            );
        }
    }
}
