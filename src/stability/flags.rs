//! The automatic flags that do not depend on time order: GNSS/INS quality, strip-dependent
//! attitude jumps, boresight outliers, the σ0 test, position offsets, unresolvable parameters.
//! Each compares a day with the robust (median/MAD) picture of all days, so the days' order
//! cannot matter. The sequential tests (χ², CUSUM) live in `change.rs`.

use std::collections::BTreeMap;

use serde::Serialize;

use super::acceptance;
use super::combine::{CombinedDay, FlightStrips};
use super::day::canonical_parameter;
use super::explanation::Explanation;
use super::options::StabilityOptions;
use super::statistics::{Distribution, median, normal_quantile, quantile, robust_scale};
use super::units::DisplayUnit;

/// What a flag says is wrong with a day.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FlagKind {
    /// EO differences (tables 2, 3) much worse than the installation's typical level or than
    /// the a priori precision.
    GnssInsQuality,
    /// Attitude (mostly heading) offsets that differ between strips (gyro scale factor, seed
    /// paper Feb 18): from the estimated w0ₛ or from the strip means of the EO differences.
    StripAttitudeJump,
    /// A boresight angle far from the robust long-term centre.
    BoresightOutlier,
    /// σ0 failed its global test.
    Sigma0Test,
    /// A significant position offset unlike the other days'.
    PositionOffset,
    /// χ² congruence test of the boresight triple against the accepted calibration.
    ChangeTest,
    /// Two-sided CUSUM of one angle: a step or a slow drift.
    Cusum,
    /// A boresight angle too correlated with another parameter to be resolved on this day.
    Unresolvable,
    /// One of the installation's acceptance thresholds (`acceptance` in its settings) is
    /// exceeded; `parameter` names it and `excess` says by how much.
    AcceptanceThreshold,
}

impl FlagKind {
    /// The snake_case name the report uses.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::GnssInsQuality => "gnss_ins_quality",
            Self::StripAttitudeJump => "strip_attitude_jump",
            Self::BoresightOutlier => "boresight_outlier",
            Self::Sigma0Test => "sigma0_test",
            Self::PositionOffset => "position_offset",
            Self::ChangeTest => "change_test",
            Self::Cusum => "cusum",
            Self::Unresolvable => "unresolvable",
            Self::AcceptanceThreshold => "acceptance_threshold",
        }
    }

    /// Whether a flag of this kind keeps the day out of the recommendation (docs/stability.md,
    /// "Which flags exclude a day"): those that say the day's boresight is unreliable. A failed
    /// σ0 test says the a priori weights did not fit; the boresight σ is already scaled by σ0,
    /// so it only warns (a gross σ0 is caught by the `sigma0` acceptance threshold). A position
    /// offset concerns the GNSS datum of the day, not the boresight.
    pub fn excludes(self) -> bool {
        !matches!(self, Self::Sigma0Test | Self::PositionOffset)
    }
}

/// One automatic flag with its evidence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Flag {
    pub kind: FlagKind,
    pub parameter: String,
    pub statistic: f64,
    pub threshold: f64,
    pub message: Explanation,
    /// The flag keeps the day out of the recommendation unless a reviewer accepts it; a flag
    /// that does not is a warning.
    pub excludes: bool,
    /// statistic − threshold, where both are in `unit` (acceptance thresholds).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub excess: Option<f64>,
    /// The unit of statistic and threshold where they have one (`m`, an angle unit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unit: Option<&'static str>,
}

impl Flag {
    /// A test's flag: excluding as its kind says, statistic and threshold without a unit.
    pub fn new(
        kind: FlagKind,
        parameter: impl Into<String>,
        statistic: f64,
        threshold: f64,
        message: Explanation,
    ) -> Self {
        Self {
            kind,
            parameter: parameter.into(),
            statistic,
            threshold,
            message,
            excludes: kind.excludes(),
            excess: None,
            unit: None,
        }
    }
}

pub(crate) const ANGLES: [&str; 3] = ["omega", "phi", "kappa"];
const ANGLE_SYMBOLS: [&str; 3] = ["ω", "φ", "κ"];
const AXES: [&str; 3] = ["x", "y", "z"];

pub(crate) fn fmt_angle(rad: f64, unit: DisplayUnit) -> String {
    match unit {
        DisplayUnit::Rad => format!("{:.3e} rad", rad),
        DisplayUnit::Gon | DisplayUnit::Deg => format!("{:.4} {}", unit.from_rad(rad), unit.name()),
        _ => format!("{:.2} {}", unit.from_rad(rad), unit.name()),
    }
}

/// The order-independent flags and unresolved parameters of every day.
pub(crate) struct StaticFlags {
    pub flags: Vec<Vec<Flag>>,
    pub unresolved: Vec<Vec<String>>,
}

/// `segment[i]` is day i's segment; `review_excluded[i]` keeps excluded days out of the robust
/// centres (their EO quality still counts towards the typical level: it describes the GNSS/INS).
pub(crate) fn static_flags(
    days: &[CombinedDay],
    segment: &[usize],
    review_excluded: &[bool],
    options: &StabilityOptions,
) -> StaticFlags {
    let mut flags: Vec<Vec<Flag>> = vec![Vec::new(); days.len()];
    let unresolved: Vec<Vec<String>> = days
        .iter()
        .map(|d| unresolved_parameters(d, options.correlation_limit))
        .collect();
    gnss_ins_quality(days, options, &mut flags);
    for (day, out) in days.iter().zip(flags.iter_mut()) {
        strip_attitude_jump(day, options, out);
        sigma0_test(day, out);
        acceptance::static_flags(day, &options.acceptance, options.angle_unit, out);
    }
    for (i, names) in unresolved.iter().enumerate() {
        for name in names.iter().filter(|n| n.starts_with("boresight.")) {
            let (partner, rho) = strongest_partner(&days[i], name);
            flags[i].push(Flag {
                kind: FlagKind::Unresolvable,
                excludes: FlagKind::Unresolvable.excludes(),
                excess: None,
                unit: None,
                parameter: name.clone(),
                statistic: rho.abs(),
                threshold: options.correlation_limit,
                message: {
                    let (name, limit) = (name.clone(), options.correlation_limit);
                    Explanation::new(move |f| {
                        write!(
                            f,
                            "{name} correlates with {partner} at ρ = {rho:.3} (limit {limit:.2}): \
                             not resolvable on this day, so it is kept out of the long-term \
                             statistics."
                        )
                    })
                },
            });
        }
    }
    let n_segments = segment.last().map_or(0, |s| s + 1);
    for s in 0..n_segments {
        let members: Vec<usize> = (0..days.len()).filter(|&i| segment[i] == s).collect();
        boresight_outliers(days, &members, review_excluded, options, &mut flags);
        position_offsets(
            days,
            &members,
            review_excluded,
            &unresolved,
            options,
            &mut flags,
        );
    }
    StaticFlags { flags, unresolved }
}

fn unresolved_parameters(day: &CombinedDay, limit: f64) -> Vec<String> {
    let mut names: Vec<String> = day
        .correlations
        .iter()
        .filter(|c| c.rho.abs() > limit)
        .flat_map(|c| [canonical_parameter(&c.a), canonical_parameter(&c.b)])
        .collect();
    names.sort();
    names.dedup();
    names
}

fn strongest_partner(day: &CombinedDay, name: &str) -> (String, f64) {
    day.correlations
        .iter()
        .filter_map(|c| {
            let (a, b) = (canonical_parameter(&c.a), canonical_parameter(&c.b));
            if a == name {
                Some((b, c.rho))
            } else if b == name {
                Some((a, c.rho))
            } else {
                None
            }
        })
        .max_by(|x, y| x.1.abs().total_cmp(&y.1.abs()))
        .unwrap_or_default()
}

/// The median and robust scale of one EO statistic over a group of days.
type Typical = (f64, f64);

/// Per EO axis: ratio to the median day of the same EO reference adjustment, against
/// max(eo_ratio_min, 1 + z₁₋α · 1.4826·MAD/median)
/// (a robust one-sided z-test on the STDs, with a floor for tight installations); and, where
/// the a priori precision and degrees of freedom are known, ν·s²/σ²_prior against χ²₁₋α(ν).
fn gnss_ins_quality(days: &[CombinedDay], options: &StabilityOptions, flags: &mut [Vec<Flag>]) {
    let z = normal_quantile(1.0 - options.alpha);
    let unit = options.angle_unit;
    for attitude in [false, true] {
        let get = |d: &CombinedDay| {
            if attitude {
                d.eo_std_attitude
            } else {
                d.eo_std_position_m
            }
        };
        for axis in 0..3 {
            let parameter = if attitude {
                format!("eo_std_attitude.{}", ANGLES[axis])
            } else {
                format!("eo_std_position.{}", AXES[axis])
            };
            let show = move |v: f64| {
                if attitude {
                    fmt_angle(v, unit)
                } else {
                    format!("{v:.3} m")
                }
            };
            let what = move || {
                if attitude {
                    format!("attitude {}", ANGLE_SYMBOLS[axis])
                } else {
                    format!("position {}", AXES[axis].to_uppercase())
                }
            };
            // Like with like: a day's STDs against the days whose EO differences were taken
            // against the same reference adjustment (with or without self-calibration, or
            // another program's): a control-only reference without self-calibration leaves
            // the image deformation in the differences, and so larger STDs.
            let mut groups: BTreeMap<Option<&str>, Vec<f64>> = BTreeMap::new();
            for d in days {
                if let Some(v) = get(d) {
                    groups
                        .entry(d.eo_reference.as_deref())
                        .or_default()
                        .push(v[axis]);
                }
            }
            let typical: BTreeMap<Option<&str>, Typical> = groups
                .into_iter()
                .filter(|(_, values)| values.len() >= options.min_days_robust)
                .filter_map(|(reference, values)| {
                    let t = median(&values).zip(robust_scale(&values))?;
                    (t.0 > 0.0).then_some((reference, t))
                })
                .collect();
            for (day, out) in days.iter().zip(flags.iter_mut()) {
                let Some(s) = get(day).map(|v| v[axis]) else {
                    continue;
                };
                if let Some(&(med, scale)) = typical.get(&day.eo_reference.as_deref()) {
                    let ratio = s / med;
                    let threshold = options.eo_ratio_min.max(1.0 + z * scale / med);
                    if ratio > threshold {
                        out.push(Flag {
                            kind: FlagKind::GnssInsQuality,
                            excludes: FlagKind::GnssInsQuality.excludes(),
                            excess: None,
                            unit: None,
                            parameter: parameter.clone(),
                            statistic: ratio,
                            threshold,
                            message: Explanation::new(move |f| {
                                write!(
                                    f,
                                    "GNSS/INS {}: the STD of the EO differences is {}, {ratio:.1} \
                                     × the median day's {} (limit {threshold:.1} ×); this day's \
                                     GNSS/INS is worse than usual and its boresight less reliable.",
                                    what(),
                                    show(s),
                                    show(med)
                                )
                            }),
                        });
                    }
                }
                let prior = if attitude {
                    day.eo_apriori_attitude.or(options.apriori_eo_attitude_rad)
                } else {
                    day.eo_apriori_position_m.or(options.apriori_eo_position_m)
                };
                if let (Some(prior), Some(dof)) = (prior, day.eo_dof.filter(|&d| d > 0)) {
                    let Some(threshold) = quantile(
                        Distribution::ChiSquared(f64::from(dof)),
                        1.0 - options.alpha,
                    ) else {
                        continue;
                    };
                    let statistic = f64::from(dof) * (s / prior[axis]).powi(2);
                    if statistic > threshold {
                        out.push(Flag {
                            kind: FlagKind::GnssInsQuality,
                            excludes: FlagKind::GnssInsQuality.excludes(),
                            excess: None,
                            unit: None,
                            parameter: parameter.clone(),
                            statistic,
                            threshold,
                            message: {
                                let prior = prior[axis];
                                Explanation::new(move |f| {
                                    write!(
                                        f,
                                        "GNSS/INS {}: the STD of the EO differences, {}, exceeds \
                                         the a priori {} (χ² = {statistic:.1} > {threshold:.1} \
                                         with {dof} degrees of freedom).",
                                        what(),
                                        show(s),
                                        show(prior)
                                    )
                                })
                            },
                        });
                    }
                }
            }
        }
    }
}

/// Strip-dependent attitude: the estimated heading offsets w0ₛ where the adjustment has them
/// ([`heading_offset_jump`]), and the strip means of the EO differences for the angles and
/// flights they do not cover ([`strip_mean_jump`]), so that one jump is flagged once.
fn strip_attitude_jump(day: &CombinedDay, options: &StabilityOptions, out: &mut Vec<Flag>) {
    heading_offset_jump(day, options, out);
    let tests: Vec<(&FlightStrips, usize)> = day
        .strip_attitude
        .iter()
        .flat_map(|f| {
            let angles = if f.heading_offsets_estimated { 2 } else { 3 };
            (0..angles).map(move |axis| (f, axis))
        })
        .collect();
    // Bonferroni over the day's angle tests: the day's false-alarm rate stays at α.
    let alpha = options.alpha / tests.len().max(1) as f64;
    for (flight, axis) in tests {
        if let Some(flag) = strip_mean_jump(flight, axis, alpha, options.angle_unit) {
            out.push(flag);
        }
    }
}

/// Zero-sum heading offsets w0ₛ: any |w0ₛ|/σₛ beyond the two-sided normal quantile (Bonferroni
/// over the strips) means κ jumps between strips.
fn heading_offset_jump(day: &CombinedDay, options: &StabilityOptions, out: &mut Vec<Flag>) {
    let strips = &day.strip_offsets;
    if strips.len() < 2 {
        return;
    }
    let m = strips.len() as f64;
    let threshold = normal_quantile(1.0 - options.alpha / (2.0 * m));
    let worst = strips
        .iter()
        .filter(|s| s.sigma_rad > 0.0)
        .map(|s| (s, s.w0_rad.abs() / s.sigma_rad))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    let Some((_, statistic)) = worst else { return };
    if statistic <= threshold {
        return;
    }
    let hi = strips
        .iter()
        .max_by(|a, b| a.w0_rad.total_cmp(&b.w0_rad))
        .unwrap_or(&strips[0]);
    let lo = strips
        .iter()
        .min_by(|a, b| a.w0_rad.total_cmp(&b.w0_rad))
        .unwrap_or(&strips[0]);
    out.push(Flag {
        kind: FlagKind::StripAttitudeJump,
        excludes: FlagKind::StripAttitudeJump.excludes(),
        excess: None,
        unit: None,
        parameter: "attitude_offsets.w0".to_string(),
        statistic,
        threshold,
        message: {
            let (jump, unit) = (hi.w0_rad - lo.w0_rad, options.angle_unit);
            let (hi, lo) = (hi.strip.clone(), lo.strip.clone());
            Explanation::new(move |f| {
                write!(
                    f,
                    "The GNSS/INS heading κ jumps by {} between strip {hi} and strip {lo} \
                     (|w0|/σ = {statistic:.1} > {threshold:.2}); typical of a gyro scale-factor \
                     error between opposite flight directions.",
                    fmt_angle(jump, unit),
                )
            })
        },
    });
}

/// One-way analysis of variance of one angle's GNSS/INS minus control-only differences over
/// the strips of a flight: with strip means x̄ₛ, population STDs sₛ and counts nₛ (N in all,
/// k strips, x̄ the overall mean),
/// F = [Σ nₛ (x̄ₛ − x̄)² / (k − 1)] / [Σ nₛ sₛ² / (N − k)] ~ F(k − 1, N − k)
/// where the strips share one mean; for two strips F = t², the pooled two-sample t. The
/// within-strip scatter is the day's own per-exposure precision, so a noisy day (Feb 19) is
/// not mistaken for a jump. Flagged above the F quantile at 1 − `alpha`.
fn strip_mean_jump(
    flight: &FlightStrips,
    axis: usize,
    alpha: f64,
    unit: DisplayUnit,
) -> Option<Flag> {
    let strips = &flight.strips;
    let k = strips.len();
    let total: u32 = strips.iter().map(|s| s.n).sum();
    if k < 2 || total < k as u32 + 2 {
        return None;
    }
    let n_total = f64::from(total);
    let grand = strips
        .iter()
        .map(|s| f64::from(s.n) * s.mean_rad[axis])
        .sum::<f64>()
        / n_total;
    let between: f64 = strips
        .iter()
        .map(|s| f64::from(s.n) * (s.mean_rad[axis] - grand).powi(2))
        .sum();
    let within: f64 = strips
        .iter()
        .map(|s| f64::from(s.n) * s.std_rad[axis].powi(2))
        .sum();
    let (df_between, df_within) = ((k - 1) as f64, n_total - k as f64);
    let pooled = (within / df_within).sqrt();
    if !(pooled > 0.0 && pooled.is_finite()) {
        return None;
    }
    let statistic = (between / df_between) / (within / df_within);
    let threshold = quantile(
        Distribution::FisherSnedecor(df_between, df_within),
        1.0 - alpha,
    )?;
    if statistic <= threshold {
        return None;
    }
    let hi = strips
        .iter()
        .max_by(|a, b| a.mean_rad[axis].total_cmp(&b.mean_rad[axis]))?;
    let lo = strips
        .iter()
        .min_by(|a, b| a.mean_rad[axis].total_cmp(&b.mean_rad[axis]))?;
    let (what, cause) = if axis == 2 {
        (
            "heading κ",
            "typical of a gyro scale-factor error between opposite flight directions",
        )
    } else {
        (
            if axis == 0 {
                "attitude ω"
            } else {
                "attitude φ"
            },
            "a strip-dependent GNSS/INS attitude error",
        )
    };
    let flight_name = flight.flight.clone();
    let difference = hi.mean_rad[axis] - lo.mean_rad[axis];
    let (hi, lo) = (hi.strip.clone(), lo.strip.clone());
    Some(Flag {
        kind: FlagKind::StripAttitudeJump,
        excludes: FlagKind::StripAttitudeJump.excludes(),
        excess: None,
        unit: None,
        parameter: format!("eo_strip_attitude.{}", ANGLES[axis]),
        statistic,
        threshold,
        message: Explanation::new(move |f| {
            let symbol = ANGLE_SYMBOLS[axis];
            write!(
                f,
                "The GNSS/INS {what} differs by {} between strip {hi} and strip {lo}",
                fmt_angle(difference, unit)
            )?;
            if let Some(name) = &flight_name {
                write!(f, " of flight {name}")?;
            }
            write!(
                f,
                " (strip means of GNSS/INS minus control-only {symbol}; F = {statistic:.1} > \
                 {threshold:.1} against the within-strip scatter {} over {total} exposures): \
                 {cause}, so this day's boresight {symbol} is not trustworthy.",
                fmt_angle(pooled, unit),
            )
        }),
    })
}

fn sigma0_test(day: &CombinedDay, out: &mut Vec<Flag>) {
    let Some(check) = day.sigma0 else { return };
    if check.passed {
        return;
    }
    out.push(Flag {
        kind: FlagKind::Sigma0Test,
        excludes: FlagKind::Sigma0Test.excludes(),
        excess: None,
        unit: None,
        parameter: "sigma0".to_string(),
        statistic: check.statistic,
        threshold: check.threshold,
        message: Explanation::new(move |f| {
            write!(
                f,
                "σ0 = {:.3} fails the global test (r·σ0² = {:.1} beyond {:.1}): the a priori \
                 sigmas do not fit this day's observations. A warning only: the boresight σ is \
                 scaled by σ0, and only σ0 beyond the acceptance threshold excludes the day.",
                check.sigma0, check.statistic, check.threshold
            )
        }),
    });
}

/// |x − median| / sqrt(σ² + (1.4826·MAD)²) per angle against the two-sided normal quantile;
/// centre and spread from the segment's days that no reviewer excluded.
fn boresight_outliers(
    days: &[CombinedDay],
    members: &[usize],
    review_excluded: &[bool],
    options: &StabilityOptions,
    flags: &mut [Vec<Flag>],
) {
    let threshold = normal_quantile(1.0 - options.alpha / 2.0);
    for axis in 0..3 {
        let values: Vec<f64> = members
            .iter()
            .filter(|&&i| !review_excluded[i])
            .map(|&i| days[i].boresight[axis])
            .collect();
        if values.len() < options.min_days_robust {
            return;
        }
        let (Some(centre), Some(scale)) = (median(&values), robust_scale(&values)) else {
            return;
        };
        for &i in members {
            let sigma = days[i].sigma.map_or(0.0, |s| s[axis]);
            let denominator = (sigma * sigma + scale * scale).sqrt();
            if denominator <= 0.0 {
                continue;
            }
            let deviation = days[i].boresight[axis] - centre;
            let statistic = deviation.abs() / denominator;
            if statistic > threshold {
                let unit = options.angle_unit;
                flags[i].push(Flag {
                    kind: FlagKind::BoresightOutlier,
                    excludes: FlagKind::BoresightOutlier.excludes(),
                    excess: None,
                    unit: None,
                    parameter: format!("boresight.{}", ANGLES[axis]),
                    statistic,
                    threshold,
                    message: Explanation::new(move |f| {
                        write!(
                            f,
                            "Boresight Δ{} is {} from the long-term median {}, {statistic:.1} \
                             times its combined σ and between-day scatter ({}); limit \
                             {threshold:.2}.",
                            ANGLE_SYMBOLS[axis],
                            fmt_angle(deviation, unit),
                            fmt_angle(centre, unit),
                            fmt_angle(denominator, unit)
                        )
                    }),
                });
            }
        }
    }
}

/// A block offset that is significant on its day and |v − median| / sqrt(σ² + scale²) beyond the
/// two-sided normal quantile, among the segment's days that estimated it.
fn position_offsets(
    days: &[CombinedDay],
    members: &[usize],
    review_excluded: &[bool],
    unresolved: &[Vec<String>],
    options: &StabilityOptions,
    flags: &mut [Vec<Flag>],
) {
    let threshold = normal_quantile(1.0 - options.alpha / 2.0);
    for (axis, name) in ["a0", "b0", "c0"].iter().enumerate() {
        let parameter = format!("offset.{name}");
        let usable = |i: usize| !unresolved[i].contains(&parameter);
        let values: Vec<f64> = members
            .iter()
            .filter(|&&i| !review_excluded[i] && usable(i))
            .filter_map(|&i| days[i].position_offset[axis].map(|o| o.value))
            .collect();
        if values.len() < options.min_days_robust {
            continue;
        }
        let (Some(centre), Some(scale)) = (median(&values), robust_scale(&values)) else {
            continue;
        };
        for &i in members {
            let Some(offset) = days[i].position_offset[axis].filter(|o| o.significant) else {
                continue;
            };
            if !usable(i) {
                continue;
            }
            let denominator = (offset.sigma * offset.sigma + scale * scale).sqrt();
            if denominator <= 0.0 {
                continue;
            }
            let statistic = (offset.value - centre).abs() / denominator;
            if statistic > threshold {
                flags[i].push(Flag {
                    kind: FlagKind::PositionOffset,
                    excludes: FlagKind::PositionOffset.excludes(),
                    excess: None,
                    unit: None,
                    parameter: parameter.clone(),
                    statistic,
                    threshold,
                    message: Explanation::new(move |f| {
                        write!(
                            f,
                            "Position offset {name} = {:.3} m ± {:.3} m is significant and unlike \
                             the other days (median {centre:.3} m, {statistic:.1} × the combined \
                             scatter {denominator:.3} m; limit {threshold:.2}).",
                            offset.value, offset.sigma
                        )
                    }),
                });
            }
        }
    }
}
