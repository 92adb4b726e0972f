//! The recommended calibration: the mean boresight of the accepted days of the current segment
//! (after the last event that changed the calibration), σ = s_sample/√n (the standard error of
//! the mean, with the between-day scatter s as the precision of one day: day-to-day variation,
//! not the formal σ of one adjustment, is what production meets). With one day, its own σ.

use chrono::NaiveDate;
use serde::Serialize;

use super::combine::CombinedDay;
use super::report::{AngleValue, BoresightValues, LengthValue, Recommended};
use super::statistics::{Moments3, mean, std_sample, tidy};
use super::units::DisplayUnit;

/// The days as the analysis judged them (radians), in time order.
pub(crate) struct Judged<'a> {
    pub days: &'a [CombinedDay],
    pub segment: &'a [usize],
    pub excluded: &'a [bool],
    pub unresolved: &'a [Vec<String>],
    /// Segment-opening event days, in order: segment k + 1 starts at `segment_starts[k]`.
    pub segment_starts: &'a [NaiveDate],
}

pub(crate) fn boresight_values(
    mean: [f64; 3],
    sigma: Option<[f64; 3]>,
    unit: DisplayUnit,
) -> BoresightValues {
    let v = |i: usize| AngleValue {
        value: tidy(unit.from_rad(mean[i])),
        sigma: sigma.map(|s| tidy(unit.from_rad(s[i]))),
    };
    BoresightValues {
        omega: v(0),
        phi: v(1),
        kappa: v(2),
    }
}

fn sigma_of_mean(moments: &Moments3, single: Option<[f64; 3]>) -> Option<[f64; 3]> {
    match moments.var_sample() {
        Some(var) => Some(var.map(|v| (v / moments.n() as f64).sqrt())),
        None => single,
    }
}

/// The recommendation now: over the accepted days of the last segment.
pub(crate) fn recommended(
    judged: &Judged<'_>,
    unit: DisplayUnit,
    with_vertical_offset: bool,
) -> Recommended {
    let current = judged.segment_starts.len();
    let accepted: Vec<usize> = (0..judged.days.len())
        .filter(|&i| judged.segment[i] == current && !judged.excluded[i])
        .collect();
    let mut moments = Moments3::new(
        accepted
            .first()
            .map_or([0.0; 3], |&i| judged.days[i].boresight),
    );
    for &i in &accepted {
        moments.add(&judged.days[i].boresight);
    }
    let single = accepted.first().and_then(|&i| judged.days[i].sigma);
    let boresight = moments
        .mean()
        .map(|m| boresight_values(m, sigma_of_mean(&moments, single), unit));
    let vertical_offset_m = with_vertical_offset
        .then(|| {
            let c0: Vec<f64> = accepted
                .iter()
                .filter(|&&i| !judged.unresolved[i].iter().any(|p| p == "offset.c0"))
                .filter_map(|&i| judged.days[i].position_offset[2].map(|o| o.value))
                .collect();
            mean(&c0).map(|value| LengthValue {
                value,
                sigma: std_sample(&c0).map(|s| s / (c0.len() as f64).sqrt()),
                n: c0.len(),
            })
        })
        .flatten();
    Recommended {
        boresight,
        days: accepted.iter().map(|&i| judged.days[i].day).collect(),
        segment: current,
        vertical_offset_m,
    }
}

/// The mean boresight (rad) of the accepted days of each segment, `None` where it has none.
pub(crate) fn segment_means(judged: &Judged<'_>) -> Vec<Option<[f64; 3]>> {
    (0..=judged.segment_starts.len())
        .map(|k| {
            let mut members = (0..judged.days.len())
                .filter(|&i| judged.segment[i] == k && !judged.excluded[i])
                .map(|i| judged.days[i].boresight);
            let first = members.next()?;
            let mut moments = Moments3::new(first);
            moments.add(&first);
            for b in members {
                moments.add(&b);
            }
            moments.mean()
        })
        .collect()
}

/// The recommendation valid from `valid_from` until the next entry's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecommendationEntry {
    pub valid_from: NaiveDate,
    pub segment: usize,
    /// Accepted days it rests on.
    pub n: usize,
    /// `null` from a calibration-changing event until the first accepted day after it.
    pub boresight: Option<BoresightValues>,
}

/// Every change of the recommendation, in time order, with today's flags and reviews.
pub(crate) fn history(judged: &Judged<'_>, unit: DisplayUnit) -> Vec<RecommendationEntry> {
    let mut out: Vec<RecommendationEntry> = Vec::new();
    let mut push = |entry: RecommendationEntry| {
        if out
            .last()
            .is_some_and(|last| last.valid_from == entry.valid_from)
        {
            out.pop();
        }
        out.push(entry);
    };
    let mut segment = 0;
    let mut moments = Moments3::new([0.0; 3]);
    let mut single = None;
    let mut next_start = 0;
    for (i, day) in judged.days.iter().enumerate() {
        // Events that open segments up to this day.
        while next_start < judged.segment_starts.len()
            && judged.segment_starts[next_start] <= day.day
        {
            segment = next_start + 1;
            moments = Moments3::new(day.boresight);
            single = None;
            push(RecommendationEntry {
                valid_from: judged.segment_starts[next_start],
                segment,
                n: 0,
                boresight: None,
            });
            next_start += 1;
        }
        if judged.excluded[i] {
            continue;
        }
        if moments.n() == 0 {
            moments = Moments3::new(day.boresight);
            single = day.sigma;
        }
        moments.add(&day.boresight);
        push(RecommendationEntry {
            valid_from: day.day,
            segment,
            n: moments.n(),
            boresight: moments
                .mean()
                .map(|m| boresight_values(m, sigma_of_mean(&moments, single), unit)),
        });
    }
    for (k, &start) in judged.segment_starts.iter().enumerate().skip(next_start) {
        push(RecommendationEntry {
            valid_from: start,
            segment: k + 1,
            n: 0,
            boresight: None,
        });
    }
    out
}

/// The recommendation in force on `day`: the last entry that became valid on or before it.
pub fn recommended_on(
    history: &[RecommendationEntry],
    day: NaiveDate,
) -> Option<&RecommendationEntry> {
    let k = history.partition_point(|e| e.valid_from <= day);
    k.checked_sub(1).map(|k| &history[k])
}
