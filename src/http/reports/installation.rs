//! The long-term report of an installation (issue 12): the recommendation and its history,
//! table 4 (mean and STDs of all and of the accepted days), figure 7 (the daily boresight with
//! the rolling mean ± STD), the days with their flags and reviews, events, and the DG forecast
//! summary (table 5). Angles in the installation's display unit.

use std::fmt::Write;

use chrono::NaiveDate;

use super::html::{Series, esc, line_plot, num, page, table};
use crate::stability::{DisplayUnit, RecommendationEntry, StabilityReport, SummaryStats};

const ANGLES: [(&str, &str); 3] = [("omega", "Δω"), ("phi", "Δφ"), ("kappa", "Δκ")];

/// Renders the report; `history` is [`crate::stability::recommendation_history`] of the same
/// inputs, `unit` the report's.
pub fn render(
    report: &StabilityReport,
    history: &[RecommendationEntry],
    unit: DisplayUnit,
) -> String {
    let d = unit.decimals();
    let u = unit.name();
    let accepted = report.days.iter().filter(|x| !x.excluded).count();
    let mut body = format!(
        "<h1>Long-term calibration report: {}</h1>\
         <p><span id=\"days\">{}</span> days ({} accepted, {} excluded) from {} to {} · angles \
         in <b id=\"unit\">{u}</b> · rolling window {} days</p>",
        esc(&report.installation),
        report.days.len(),
        accepted,
        report.days.len() - accepted,
        report
            .days
            .first()
            .map_or_else(|| "–".into(), |x| x.day.to_string()),
        report
            .days
            .last()
            .map_or_else(|| "–".into(), |x| x.day.to_string()),
        report.window_days,
    );

    // The recommendation.
    body.push_str("<h2>Recommended calibration</h2>");
    match &report.recommended.boresight {
        Some(b) => {
            let rows: Vec<Vec<String>> = b
                .as_array()
                .iter()
                .zip(ANGLES)
                .map(|(a, (key, name))| {
                    vec![
                        name.to_string(),
                        format!(
                            "<span id=\"recommended-{key}\">{}</span>",
                            num(Some(a.value), d)
                        ),
                        num(a.sigma, d),
                    ]
                })
                .collect();
            body.push_str(&table(
                "recommended",
                &[
                    "angle",
                    &format!("mean ({u})"),
                    &format!("σ of the mean ({u})"),
                ],
                &rows,
            ));
            let _ = write!(
                body,
                "<p>The mean of the {} accepted days of segment {}.</p>",
                report.recommended.days.len(),
                report.recommended.segment
            );
        }
        None => body.push_str(
            "<p class=\"warn\">No accepted day in the current segment: no recommendation.</p>",
        ),
    }
    if !history.is_empty() {
        let rows: Vec<Vec<String>> = history
            .iter()
            .map(|h| {
                let mut row = vec![
                    h.valid_from.to_string(),
                    h.segment.to_string(),
                    h.n.to_string(),
                ];
                row.extend((0..3).map(|i| num(h.boresight.map(|b| b.as_array()[i].value), d)));
                row
            })
            .collect();
        body.push_str("<p>Its history (judged with today's flags and reviews):</p>");
        body.push_str(&table(
            "recommendation-history",
            &[
                "valid from",
                "segment",
                "days",
                &format!("Δω ({u})"),
                &format!("Δφ ({u})"),
                &format!("Δκ ({u})"),
            ],
            &rows,
        ));
    }

    // Table 4.
    let stats_rows = |name: &str, s: &SummaryStats| {
        let mut rows = Vec::new();
        for (what, v) in [
            ("mean", s.mean),
            ("STD (sample)", s.std_sample),
            ("STD (population)", s.std_population),
        ] {
            let mut row = vec![format!("{name}: {what}"), s.n.to_string()];
            row.extend((0..3).map(|i| num(v.map(|v| v[i]), d)));
            rows.push(row);
        }
        rows
    };
    let mut rows = stats_rows("all days", &report.summary.all);
    rows.extend(stats_rows("accepted days", &report.summary.accepted));
    body.push_str("<h2>Boresight over the days (table 4)</h2>");
    body.push_str(&table(
        "table-4",
        &[
            "",
            "n",
            &format!("Δω ({u})"),
            &format!("Δφ ({u})"),
            &format!("Δκ ({u})"),
        ],
        &rows,
    ));

    // Figure 7.
    body.push_str(&format!(
        "<h2>Figure 7: daily boresight</h2><p class=\"muted\">Points: each day (hollow: \
         excluded). Band: the rolling mean ± the rolling sample STD of the accepted days in the \
         trailing {} days.</p>",
        report.window_days
    ));
    let first = report.days.first().map(|x| x.day);
    let x = |day: NaiveDate| first.map_or(0.0, |f| (day - f).num_days() as f64);
    let ticks: Vec<(f64, String)> = {
        let n = report.days.len();
        let step = (n / 6).max(1);
        report
            .days
            .iter()
            .step_by(step)
            .map(|day| (x(day.day), day.day.format("%Y-%m-%d").to_string()))
            .collect()
    };
    for (i, (key, name)) in ANGLES.iter().enumerate() {
        let points: Vec<(f64, f64)> = report
            .days
            .iter()
            .map(|day| (x(day.day), day.boresight.as_array()[i].value))
            .collect();
        let hollow: Vec<bool> = report.days.iter().map(|day| day.excluded).collect();
        let band: Vec<(f64, f64, f64)> = report
            .rolling
            .iter()
            .filter_map(|r| {
                let mean = r.mean?[i];
                let s = r.std_sample.map_or(0.0, |s| s[i]);
                Some((x(r.day), mean - s, mean + s))
            })
            .collect();
        body.push_str(&line_plot(
            &format!("figure-7-{key}"),
            &format!("{name} per day"),
            "day",
            &format!("{name} ({u})"),
            &ticks,
            &[Series {
                name: &format!("{name}; band: rolling mean ± STD"),
                points,
                band: Some(band),
                colour: "#1f5fa8",
                hollow,
            }],
        ));
    }

    // The days.
    body.push_str("<h2>Days</h2>");
    let rows: Vec<Vec<String>> = report
        .days
        .iter()
        .map(|day| {
            let b = day.boresight.as_array();
            let reasons: Vec<String> = day
                .flags
                .iter()
                .map(|f| {
                    format!(
                        "<span class=\"{}\" title=\"{}\">{}: {}</span>",
                        if f.excludes { "warn" } else { "muted" },
                        esc(&f.message.to_string()),
                        esc(f.kind.as_str()),
                        esc(&f.parameter)
                    )
                })
                .collect();
            vec![
                day.day.to_string(),
                esc(&day.flights.join(", ")),
                esc(&day.sources.join(", ")),
                num(Some(b[0].value), d),
                num(Some(b[1].value), d),
                num(Some(b[2].value), d),
                num(day.sigma0, 2),
                if day.excluded {
                    "<b class=\"warn\">excluded</b>".into()
                } else {
                    "accepted".into()
                },
                reasons.join("<br>"),
                day.review.as_ref().map_or_else(String::new, |r| {
                    esc(&format!(
                        "{} ({}, {})",
                        r.reason,
                        r.reviewer,
                        r.at.format("%Y-%m-%d")
                    ))
                }),
            ]
        })
        .collect();
    body.push_str(&table(
        "days",
        &[
            "day",
            "flights",
            "source",
            &format!("Δω ({u})"),
            &format!("Δφ ({u})"),
            &format!("Δκ ({u})"),
            "σ0",
            "",
            "flags",
            "review",
        ],
        &rows,
    ));

    // Events and table 5.
    if !report.events.is_empty() {
        body.push_str("<h2>Events</h2>");
        let rows: Vec<Vec<String>> = report
            .events
            .iter()
            .map(|e| {
                vec![
                    e.day.to_string(),
                    esc(serde_json::to_value(e.kind)
                        .ok()
                        .as_ref()
                        .and_then(|v| v.as_str())
                        .unwrap_or("")),
                    esc(&e.note),
                    if e.segments {
                        "new segment".into()
                    } else {
                        String::new()
                    },
                ]
            })
            .collect();
        body.push_str(&table("events", &["day", "kind", "note", ""], &rows));
    }
    let dg = &report.dg_forecast_summary;
    body.push_str("<h2>DG forecast with the long-term calibration (table 5)</h2>");
    let _ = write!(
        body,
        "<p>{} days with check points; mean RMS X/Y/Z: <span id=\"dg-mean\">{}</span> m{}</p>",
        dg.n,
        dg.mean_rms_m
            .map_or_else(|| "–".into(), |m| m.map(|v| num(Some(v), 3)).join(" / ")),
        if dg.refreshing {
            " (being recomputed)"
        } else {
            ""
        }
    );
    page(
        &format!("dgcal long-term report {}", report.installation),
        "installation",
        &body,
    )
}
