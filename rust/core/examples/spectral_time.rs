//! Times spectral clustering of 6-D blobs: `spectral_time N K`.
use manigraph_core::cluster::{SpectralOptions, spectral_clustering};
use manigraph_core::rng::SplitMix64;
fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let (n, k) = (a[0], a[1]);
    let mut rng = SplitMix64::new(1);
    let centres: Vec<f64> = (0..k * 6).map(|_| (rng.next_f64() - 0.5) * 20.0).collect();
    let mut pts = Vec::new();
    for i in 0..n {
        let c = i % k;
        for j in 0..6 {
            let e: f64 = (0..4).map(|_| rng.next_f64() - 0.5).sum::<f64>() * 1.7;
            pts.push(centres[c * 6 + j] + e);
        }
    }
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let r = spectral_clustering(&pts, 6, &SpectralOptions::default()).unwrap();
        println!("{:.4} s, k = {}", t.elapsed().as_secs_f64(), r.n_clusters);
    }
}
