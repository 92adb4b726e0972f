//! Deterministic random streams and the noise and blunders drawn from them.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

use super::projection::InteriorOrientation;

/// An independent stream for (`seed`, `stream`): day k of a series is the same whether 3 or 30
/// days are asked for. SplitMix64 decorrelates neighbouring seeds before ChaCha sees them.
pub fn stream(seed: u64, stream: u64) -> StdRng {
    let mut z = seed
        ^ stream
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    StdRng::seed_from_u64(z ^ (z >> 31))
}

/// One draw of N(0, σ²): σ times a standard normal (`rand_distr::Normal` with mean 0 does the
/// same); σ = 0 gives exactly 0.
pub fn gauss(rng: &mut StdRng, sigma: f64) -> f64 {
    if sigma == 0.0 {
        return 0.0;
    }
    let z: f64 = rng.sample(StandardNormal);
    sigma * z
}

/// Three independent draws with per-axis σ.
pub fn gauss3(rng: &mut StdRng, sigma: [f64; 3]) -> [f64; 3] {
    [
        gauss(rng, sigma[0]),
        gauss(rng, sigma[1]),
        gauss(rng, sigma[2]),
    ]
}

/// Uniform in [lo, hi).
pub fn uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    if hi <= lo {
        return lo;
    }
    rng.random_range(lo..hi)
}

/// Picks `count` distinct indices of `0..n`, preferring those with `preferred(i)` (a blunder in
/// a point seen three or more times is what snooping can localise); fewer if `n` is smaller.
pub fn pick_distinct(
    rng: &mut StdRng,
    n: usize,
    count: usize,
    preferred: impl Fn(usize) -> bool,
) -> Vec<usize> {
    let mut first: Vec<usize> = (0..n).filter(|&i| preferred(i)).collect();
    let mut rest: Vec<usize> = (0..n).filter(|&i| !preferred(i)).collect();
    let mut out = Vec::with_capacity(count.min(n));
    for pool in [&mut first, &mut rest] {
        while out.len() < count && !pool.is_empty() {
            let k = rng.random_range(0..pool.len());
            out.push(pool.swap_remove(k));
        }
    }
    out
}

/// Adds `blunder_um` to one coordinate (x or y, either sign) of distinct observations, preferring
/// points seen at least three times, and keeps every coordinate inside the format.
/// Observations are (exposure, point, xy); returns (observation index, [dx, dy] mm).
pub fn plant_blunders(
    io: &InteriorOrientation,
    observations: &mut [(usize, usize, [f64; 2])],
    count: usize,
    blunder_um: f64,
    point_count: usize,
    rng: &mut StdRng,
) -> Vec<(usize, [f64; 2])> {
    if count == 0 || blunder_um == 0.0 {
        return Vec::new();
    }
    let mut rays = vec![0usize; point_count];
    for &(_, p, _) in observations.iter() {
        rays[p] += 1;
    }
    let size = blunder_um / 1000.0;
    let order = pick_distinct(
        rng,
        observations.len(),
        observations.len().min(count * 4 + 16),
        |i| rays[observations[i].1] >= 3,
    );
    let mut out = Vec::new();
    for i in order {
        if out.len() == count {
            break;
        }
        let axis = usize::from(uniform(rng, 0.0, 1.0) < 0.5);
        let sign = if uniform(rng, 0.0, 1.0) < 0.5 {
            -1.0
        } else {
            1.0
        };
        for s in [sign, -sign] {
            let mut d = [0.0; 2];
            d[axis] = s * size;
            let xy = observations[i].2;
            let moved = [xy[0] + d[0], xy[1] + d[1]];
            if io.inside(moved, 0.0) {
                observations[i].2 = moved;
                out.push((i, d));
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f64> = (0..5).map(|_| gauss(&mut stream(7, 1), 1.0)).collect();
        let mut r = stream(7, 1);
        let b = gauss(&mut r, 1.0);
        assert_eq!(a[0], b);
        assert_ne!(gauss(&mut stream(7, 2), 1.0), b);
        assert_ne!(gauss(&mut stream(8, 1), 1.0), b);
        assert_eq!(gauss(&mut r, 0.0), 0.0);
    }

    #[test]
    fn gauss_has_the_requested_spread() {
        let mut r = stream(1, 0);
        let n = 20_000;
        let v: Vec<f64> = (0..n).map(|_| gauss(&mut r, 0.3)).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let std = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        assert!(
            mean.abs() < 0.01 && (std / 0.3 - 1.0).abs() < 0.03,
            "{mean} {std}"
        );
    }

    #[test]
    fn picks_are_distinct_and_preferred_first() {
        let picks = pick_distinct(&mut stream(3, 3), 10, 4, |i| i >= 7);
        let mut sorted = picks.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), 4);
        assert_eq!(picks[..3].iter().filter(|&&i| i >= 7).count(), 3);
        assert_eq!(pick_distinct(&mut stream(3, 3), 2, 5, |_| true).len(), 2);
    }
}
