//! Descriptive and robust statistics of daily series: mean, sample (n − 1) and population (n)
//! STD, median, MAD, the moving-range scale, and calendar-window rolling moments in O(n).

use chrono::NaiveDate;
use serde::Serialize;
use statrs::distribution::Normal;

/// Arithmetic mean; `None` for no values.
pub fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

fn sum_sq_dev(xs: &[f64]) -> Option<f64> {
    let m = mean(xs)?;
    Some(xs.iter().map(|x| (x - m) * (x - m)).sum())
}

/// Sample STD sqrt(Σ(x − x̄)² / (n − 1)); `None` below two values.
pub fn std_sample(xs: &[f64]) -> Option<f64> {
    if xs.len() < 2 {
        return None;
    }
    sum_sq_dev(xs).map(|s| (s / (xs.len() - 1) as f64).sqrt())
}

/// Population STD sqrt(Σ(x − x̄)² / n), the form of the seed paper's table 4.
pub fn std_population(xs: &[f64]) -> Option<f64> {
    sum_sq_dev(xs).map(|s| (s / xs.len() as f64).sqrt())
}

/// Median (mean of the two middle values for an even count); `None` for no values.
pub fn median(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    // Selection, not a sort: O(n), and ten years of days take many medians.
    let mut v = xs.to_vec();
    let n = v.len();
    let (below, &mut upper, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    Some(if n % 2 == 1 {
        upper
    } else {
        let lower = below
            .iter()
            .copied()
            .max_by(f64::total_cmp)
            .unwrap_or(upper);
        0.5 * (lower + upper)
    })
}

/// Median absolute deviation from the median (unscaled).
pub fn mad(xs: &[f64]) -> Option<f64> {
    let m = median(xs)?;
    let dev: Vec<f64> = xs.iter().map(|x| (x - m).abs()).collect();
    median(&dev)
}

/// 1 / Φ⁻¹(3/4): the factor that makes the MAD of normal data an estimate of σ (≈ 1.4826).
pub fn mad_to_sigma() -> f64 {
    1.0 / normal_quantile(0.75)
}

/// Robust scale 1.4826 · MAD.
pub fn robust_scale(xs: &[f64]) -> Option<f64> {
    mad(xs).map(|m| m * mad_to_sigma())
}

/// Scale from successive differences, median|xₜ − xₜ₋₁| / (√2 · Φ⁻¹(3/4)): robust to outliers and
/// blind to steps and slow drift, so it measures the day-to-day noise a step is judged against.
/// `None` below three values.
pub fn moving_range_scale(xs: &[f64]) -> Option<f64> {
    if xs.len() < 3 {
        return None;
    }
    let diffs: Vec<f64> = xs.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    median(&diffs).map(|m| m * mad_to_sigma() / std::f64::consts::SQRT_2)
}

/// `x` rounded to 12 significant digits: strips the noise of unit conversions
/// (0.0009999999999999998 → 0.001) from reported figures without touching their meaning.
pub fn tidy(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let exponent = 11 - x.abs().log10().floor() as i32;
    if !(-300..=300).contains(&exponent) {
        return x;
    }
    let scale = 10f64.powi(exponent);
    let rounded = (x * scale).round() / scale;
    if rounded.is_finite() { rounded } else { x }
}

pub(crate) fn standard_normal() -> Normal {
    Normal::standard()
}

/// A test distribution whose quantiles the flags need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Distribution {
    StandardNormal,
    ChiSquared(f64),
    FisherSnedecor(f64, f64),
}

thread_local! {
    // FxHash: ten years of days look up tens of thousands of quantiles per report.
    static QUANTILES: std::cell::RefCell<rustc_hash::FxHashMap<[u64; 4], f64>> =
        std::cell::RefCell::default();
}

/// The `p` quantile of `distribution`, memoised per thread: statrs finds χ² and F quantiles by
/// iteration (tens of µs each), and ten years of days ask for the same few thousand times.
/// `None` for invalid parameters.
pub(crate) fn quantile(distribution: Distribution, p: f64) -> Option<f64> {
    use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor};
    let key = match distribution {
        Distribution::StandardNormal => [0, p.to_bits(), 0, 0],
        Distribution::ChiSquared(k) => [1, p.to_bits(), k.to_bits(), 0],
        Distribution::FisherSnedecor(a, b) => [2, p.to_bits(), a.to_bits(), b.to_bits()],
    };
    if let Some(q) = QUANTILES.with(|m| m.borrow().get(&key).copied()) {
        return Some(q);
    }
    let q = match distribution {
        Distribution::StandardNormal => Some(standard_normal().inverse_cdf(p)),
        Distribution::ChiSquared(k) => ChiSquared::new(k).ok().map(|c| c.inverse_cdf(p)),
        Distribution::FisherSnedecor(a, b) => {
            FisherSnedecor::new(a, b).ok().map(|f| f.inverse_cdf(p))
        }
    }?;
    QUANTILES.with(|m| {
        let mut m = m.borrow_mut();
        // Bounded: parameters come from degrees of freedom, but guard against any input.
        if m.len() > 4096 {
            m.clear();
        }
        m.insert(key, q);
    });
    Some(q)
}

/// Φ⁻¹(p), memoised.
pub(crate) fn normal_quantile(p: f64) -> f64 {
    quantile(Distribution::StandardNormal, p).unwrap_or(f64::NAN)
}

/// Running first and second moments of three angles with removal, shifted by a reference value
/// so that sums of squares do not cancel catastrophically.
#[derive(Debug, Clone, Copy)]
pub struct Moments3 {
    n: usize,
    shift: [f64; 3],
    sum: [f64; 3],
    sum_sq: [f64; 3],
}

impl Moments3 {
    pub fn new(shift: [f64; 3]) -> Self {
        Self {
            n: 0,
            shift,
            sum: [0.0; 3],
            sum_sq: [0.0; 3],
        }
    }

    pub fn add(&mut self, x: &[f64; 3]) {
        self.n += 1;
        for (i, value) in x.iter().enumerate() {
            let d = value - self.shift[i];
            self.sum[i] += d;
            self.sum_sq[i] += d * d;
        }
    }

    pub fn remove(&mut self, x: &[f64; 3]) {
        self.n -= 1;
        for (i, value) in x.iter().enumerate() {
            let d = value - self.shift[i];
            self.sum[i] -= d;
            self.sum_sq[i] -= d * d;
        }
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn mean(&self) -> Option<[f64; 3]> {
        (self.n > 0).then(|| [0, 1, 2].map(|i| self.shift[i] + self.sum[i] / self.n as f64))
    }

    fn ss(&self, i: usize) -> f64 {
        let n = self.n as f64;
        (self.sum_sq[i] - self.sum[i] * self.sum[i] / n).max(0.0)
    }

    /// Sample variance per angle (n − 1); `None` below two values.
    pub fn var_sample(&self) -> Option<[f64; 3]> {
        (self.n > 1).then(|| [0, 1, 2].map(|i| self.ss(i) / (self.n - 1) as f64))
    }

    pub fn var_population(&self) -> Option<[f64; 3]> {
        (self.n > 0).then(|| [0, 1, 2].map(|i| self.ss(i) / self.n as f64))
    }
}

/// Mean and STDs of the three angles over a set of days.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary3 {
    pub n: usize,
    pub mean: Option<[f64; 3]>,
    pub std_sample: Option<[f64; 3]>,
    pub std_population: Option<[f64; 3]>,
}

/// Two-pass mean, sample and population STD of each angle.
pub fn summarise(values: &[[f64; 3]]) -> Summary3 {
    let axis = |i: usize| values.iter().map(|v| v[i]).collect::<Vec<f64>>();
    let cols = [axis(0), axis(1), axis(2)];
    let all = |f: fn(&[f64]) -> Option<f64>| -> Option<[f64; 3]> {
        Some([f(&cols[0])?, f(&cols[1])?, f(&cols[2])?])
    };
    Summary3 {
        n: values.len(),
        mean: all(mean),
        std_sample: all(std_sample),
        std_population: all(std_population),
    }
}

/// The rolling statistics on one day: the days in (day − window, day] of the same segment that
/// are included (accepted).
#[derive(Debug, Clone, PartialEq)]
pub struct RollingPoint {
    pub day: NaiveDate,
    pub n: usize,
    pub mean: Option<[f64; 3]>,
    pub std_sample: Option<[f64; 3]>,
    pub std_population: Option<[f64; 3]>,
}

/// Trailing calendar-window moments for every day, over the days with `include` set, restarted
/// at each segment change. Two pointers over the sorted days: O(n).
pub fn rolling(
    days: &[NaiveDate],
    values: &[[f64; 3]],
    include: &[bool],
    segment: &[usize],
    window_days: u32,
) -> Vec<RollingPoint> {
    let mut out = Vec::with_capacity(days.len());
    let mut start = 0;
    let mut moments = Moments3::new([0.0; 3]);
    for end in 0..days.len() {
        if end == 0 || segment[end] != segment[end - 1] {
            start = end;
            let shift = (end..days.len())
                .take_while(|&k| segment[k] == segment[end])
                .find(|&k| include[k])
                .map_or([0.0; 3], |k| values[k]);
            moments = Moments3::new(shift);
        }
        if include[end] {
            moments.add(&values[end]);
        }
        while (days[end] - days[start]).num_days() >= i64::from(window_days) {
            if include[start] {
                moments.remove(&values[start]);
            }
            start += 1;
        }
        out.push(RollingPoint {
            day: days[end],
            n: moments.n(),
            mean: moments.mean(),
            std_sample: moments.var_sample().map(|v| v.map(f64::sqrt)),
            std_population: moments.var_population().map(|v| v.map(f64::sqrt)),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_and_population_std_differ_by_n() {
        let xs = [1.0, 2.0, 3.0, 4.0];
        assert!((std_sample(&xs).unwrap() - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((std_population(&xs).unwrap() - 1.25f64.sqrt()).abs() < 1e-12);
        assert_eq!(std_sample(&[1.0]), None);
    }

    #[test]
    fn median_and_mad_resist_an_outlier() {
        let xs = [1.0, 2.0, 3.0, 4.0, 1000.0];
        assert_eq!(median(&xs), Some(3.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[2.0]), Some(2.0));
        assert_eq!(median(&[]), None);
        assert_eq!(mad(&xs), Some(1.0));
        assert!((mad_to_sigma() - 1.482_602_218_505_602).abs() < 1e-9);
    }

    #[test]
    fn moving_range_ignores_a_step() {
        let xs: Vec<f64> = (0..40)
            .map(|i| if i % 2 == 0 { 0.0 } else { 1.0 } + if i >= 20 { 50.0 } else { 0.0 })
            .collect();
        let s = moving_range_scale(&xs).unwrap();
        // Successive differences are 1 except at the step; median 1 → 1.4826/√2.
        assert!((s - mad_to_sigma() / std::f64::consts::SQRT_2).abs() < 1e-12);
    }

    #[test]
    fn rolling_matches_brute_force() {
        let start = NaiveDate::from_ymd_opt(2020, 1, 1).unwrap();
        let days: Vec<NaiveDate> = (0..200)
            .map(|i| start + chrono::Days::new(i * 3 / 2 + (i / 50) * 20))
            .collect();
        let values: Vec<[f64; 3]> = (0..200)
            .map(|i| [(i as f64 * 0.37).sin(), (i as f64).cos(), i as f64 * 1e-3])
            .collect();
        let include: Vec<bool> = (0..200).map(|i| i % 5 != 3).collect();
        let segment: Vec<usize> = (0..200).map(|i| usize::from(i >= 120)).collect();
        let got = rolling(&days, &values, &include, &segment, 30);
        for (k, point) in got.iter().enumerate() {
            let window: Vec<[f64; 3]> = (0..=k)
                .filter(|&j| {
                    include[j] && segment[j] == segment[k] && (days[k] - days[j]).num_days() < 30
                })
                .map(|j| values[j])
                .collect();
            let expect = summarise(&window);
            assert_eq!(point.n, expect.n, "day {k}");
            assert_eq!(
                point.std_sample.is_some(),
                expect.std_sample.is_some(),
                "day {k}"
            );
            if let (Some(a), Some(b)) = (point.std_sample, expect.std_sample) {
                for i in 0..3 {
                    assert!(
                        (a[i] - b[i]).abs() < 1e-9,
                        "day {k} axis {i}: {} vs {}",
                        a[i],
                        b[i]
                    );
                }
            }
            if let (Some(a), Some(b)) = (point.mean, expect.mean) {
                for i in 0..3 {
                    assert!((a[i] - b[i]).abs() < 1e-12);
                }
            }
        }
    }
}
