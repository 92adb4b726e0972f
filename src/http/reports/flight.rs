//! The per-flight calibration report (issue 12): the seed paper's tables for one flight —
//! boresight with σ (table 1), offsets and drifts with their significance, self-calibration
//! with its deformation plot (figure 1), EO differences (tables 2, 3), DG check at the check
//! points (table 5) — with σ0, redundancy, flagged observations, warnings and the day's
//! stability flags. Angles in the installation's display unit.

use std::fmt::Write;

use super::html::{esc, num, page, quiver, table};
use crate::adjust::result::{AdjustmentResult, CheckPointSet, EoDifferenceStats, TestedEstimate};
use crate::stability::{DisplayUnit, ReportDay};

/// Renders the report; `day` is the flight's day in the installation's stability report.
pub fn render(result: &AdjustmentResult, unit: DisplayUnit, day: Option<&ReportDay>) -> String {
    // Radians per unit of the result's angles.
    let k = DisplayUnit::parse(&result.angle_unit)
        .unwrap_or_default()
        .to_rad();
    let angle = |v: f64| unit.from_rad(v * k);
    let d = unit.decimals();
    let u = unit.name();
    let mut body = format!(
        "<h1>Calibration report: flight {}</h1>\
         <p>Installation <b>{}</b> · day <b id=\"day\">{}</b> · angles in <b id=\"unit\">{u}</b> \
         (the result's own unit: {})</p>",
        esc(&result.flight_id),
        esc(&result.installation),
        esc(&result.day),
        esc(&result.angle_unit)
    );

    // Adjustment summary and warnings.
    let test = &result.sigma0_test;
    let _ = write!(
        body,
        "<h2>Adjustment</h2>{}",
        table(
            "summary",
            &["", "value"],
            &[
                vec![
                    "σ0".into(),
                    format!("<span id=\"sigma0\">{:.3}</span>", result.sigma0)
                ],
                vec![
                    "redundancy".into(),
                    format!("<span id=\"redundancy\">{}</span>", result.redundancy)
                ],
                vec![
                    "global test r·σ0²".into(),
                    format!(
                        "{:.1} in [{:.1}, {:.1}] at {}: <span class=\"{}\">{}</span>",
                        test.statistic,
                        test.lower,
                        test.upper,
                        test.level,
                        if test.passed { "ok" } else { "warn" },
                        if test.passed { "passed" } else { "failed" }
                    ),
                ],
                vec![
                    "converged".into(),
                    format!("{} ({} iterations)", result.converged, result.iterations)
                ],
                vec![
                    "observations".into(),
                    format!(
                        "{} image points, {} GNSS positions, {} INS attitudes, {} control points; {} unknowns",
                        result.observations.image_points,
                        result.observations.gnss_positions,
                        result.observations.ins_attitudes,
                        result.observations.control_points,
                        result.observations.unknowns
                    ),
                ],
            ]
        )
    );
    let warnings = warnings(result);
    if !warnings.is_empty() {
        let _ = write!(body, "<h2>Warnings</h2><ul id=\"warnings\">");
        for w in &warnings {
            let _ = write!(body, "<li class=\"warn\">{}</li>", esc(w));
        }
        body.push_str("</ul>");
    }
    if let Some(day) = day {
        let _ = write!(
            body,
            "<h2>Long-term check of this day</h2><p>{}</p>",
            if day.excluded {
                "<b class=\"warn\">excluded</b> from the recommendation"
            } else {
                "<b class=\"ok\">accepted</b> into the recommendation"
            }
        );
        if !day.flags.is_empty() {
            let rows: Vec<Vec<String>> = day
                .flags
                .iter()
                .map(|f| {
                    vec![
                        esc(f.kind.as_str()),
                        esc(&f.parameter),
                        if f.excludes {
                            "excludes".into()
                        } else {
                            "warning".into()
                        },
                        esc(&f.message.to_string()),
                    ]
                })
                .collect();
            body.push_str(&table(
                "day-flags",
                &["flag", "parameter", "effect", "evidence"],
                &rows,
            ));
        }
    }

    // Table 1: the boresight.
    body.push_str("<h2>Boresight misalignment (table 1)</h2>");
    match &result.boresight {
        Some(b) => {
            let rows: Vec<Vec<String>> = [("Δω", &b.omega), ("Δφ", &b.phi), ("Δκ", &b.kappa)]
                .iter()
                .map(|(name, e)| {
                    vec![
                        (*name).to_string(),
                        num(Some(angle(e.value)), d),
                        num(Some(angle(e.sigma)), d),
                    ]
                })
                .collect();
            body.push_str(&table(
                "boresight",
                &["angle", &format!("value ({u})"), &format!("σ ({u})")],
                &rows,
            ));
        }
        None => body.push_str("<p>Held (boresight: none): nothing estimated.</p>"),
    }

    // Offsets and drifts.
    let mut rows = Vec::new();
    let mut tested =
        |group: &str, name: &str, e: &Option<TestedEstimate>, scale: f64, unit: &str| {
            if let Some(e) = e {
                rows.push(vec![
                    esc(group),
                    esc(name),
                    format!("{} {}", num(Some(e.value * scale), 4), esc(unit)),
                    format!("{} {}", num(Some(e.sigma * scale), 4), esc(unit)),
                    num(Some(e.t), 1),
                    if e.eliminated {
                        "eliminated".into()
                    } else if e.significant {
                        "<b>significant</b>".into()
                    } else {
                        "not significant".into()
                    },
                ]);
            }
        };
    for g in &result.position_offsets {
        for (name, e) in [("a0", &g.a0), ("b0", &g.b0), ("c0", &g.c0)] {
            tested(&g.group, name, e, 1.0, "m");
        }
        for (name, e) in [("a1", &g.a1), ("b1", &g.b1), ("c1", &g.c1)] {
            tested(&g.group, name, e, 1.0, "m/s");
        }
    }
    for g in &result.attitude_offsets {
        for (name, e) in [("u0", &g.u0), ("v0", &g.v0), ("w0", &g.w0)] {
            tested(&g.group, name, e, k / unit.to_rad(), u);
        }
    }
    for g in &result.attitude_drifts {
        for (name, e) in [("u1", &g.u1), ("v1", &g.v1), ("w1", &g.w1)] {
            tested(&g.group, name, e, k / unit.to_rad(), &format!("{u}/s"));
        }
    }
    if !rows.is_empty() {
        body.push_str("<h2>GNSS/INS offsets and drifts</h2>");
        body.push_str(&table(
            "offsets",
            &["group", "parameter", "value", "σ", "t", "test"],
            &rows,
        ));
    }

    // Self-calibration and figure 1.
    let sc = &result.self_calibration;
    if !sc.parameters.is_empty() {
        body.push_str("<h2>Self-calibration</h2>");
        let rows: Vec<Vec<String>> = sc
            .parameters
            .iter()
            .map(|p| {
                vec![
                    esc(&format!("{}.{}", p.set, p.name)),
                    format!("{:.4e}", p.value),
                    format!("{:.4e}", p.sigma),
                    num(Some(p.t), 1),
                    if p.eliminated {
                        "eliminated".into()
                    } else if p.significant {
                        "<b>significant</b>".into()
                    } else {
                        "not significant".into()
                    },
                ]
            })
            .collect();
        body.push_str(&table(
            "self-calibration",
            &["parameter", "value", "σ", "t", "test"],
            &rows,
        ));
        let g = &sc.deformation_grid;
        if !g.x_mm.is_empty() {
            body.push_str("<p>Total image deformation (figure 1):</p>");
            body.push_str(&quiver(
                "deformation",
                &g.x_mm,
                &g.y_mm,
                &g.dx_um,
                &g.dy_um,
                g.max_um,
            ));
        }
    }

    // Tables 2 and 3.
    let eo = &result.eo_differences;
    body.push_str("<h2>GNSS/INS minus control-only exterior orientation (tables 2, 3)</h2>");
    if eo.available {
        let mut rows = Vec::new();
        let mut stats_row = |name: &str, s: &EoDifferenceStats| {
            let triple = |v: Option<[f64; 3]>, f: &dyn Fn(f64) -> f64, dec: usize| {
                v.map_or_else(
                    || "–".to_string(),
                    |v| v.map(|x| num(Some(f(x)), dec)).join(" / "),
                )
            };
            rows.push(vec![
                esc(name),
                s.n.to_string(),
                triple(s.position_mean_m, &|x| x, 3),
                triple(s.position_std_m, &|x| x, 3),
                triple(s.attitude_mean, &angle, d),
                triple(s.attitude_std, &angle, d),
            ]);
        };
        if let Some(block) = &eo.block {
            stats_row("block", block);
        }
        for (strip, s) in &eo.strips {
            stats_row(&format!("strip {strip}"), s);
        }
        body.push_str(&table(
            "eo-differences",
            &[
                "",
                "n",
                "mean X/Y/Z (m)",
                "STD X/Y/Z (m)",
                &format!("mean ω/φ/κ ({u})"),
                &format!("STD ω/φ/κ ({u})"),
            ],
            &rows,
        ));
    } else {
        let _ = write!(
            body,
            "<p>Not available: {}</p>",
            esc(eo.reason.as_deref().unwrap_or("no control-only adjustment"))
        );
    }

    // Table 5 style: the check points.
    body.push_str("<h2>Check points</h2>");
    let set_rows = |name: &str, set: &CheckPointSet| {
        vec![
            esc(name),
            set.points.len().to_string(),
            set.rms_m
                .map_or_else(|| "–".into(), |r| r.map(|v| num(Some(v), 3)).join(" / ")),
        ]
    };
    body.push_str(&table(
        "check-rms",
        &["solution", "points", "RMS X/Y/Z (m)"],
        &[
            set_rows(
                "direct georeferencing (this flight's calibration)",
                &result.check_points.direct_georeferencing,
            ),
            set_rows("integrated (GNSS/INS-AT)", &result.check_points.integrated),
        ],
    ));
    let dg = &result.check_points.direct_georeferencing;
    if !dg.points.is_empty() {
        let rows: Vec<Vec<String>> = dg
            .points
            .iter()
            .map(|p| {
                vec![
                    esc(&p.id),
                    p.rays.to_string(),
                    num(Some(p.d_m[0]), 3),
                    num(Some(p.d_m[1]), 3),
                    num(Some(p.d_m[2]), 3),
                ]
            })
            .collect();
        body.push_str(&table(
            "check-points",
            &["point", "rays", "ΔX (m)", "ΔY (m)", "ΔZ (m)"],
            &rows,
        ));
    }

    // Flagged observations.
    body.push_str("<h2>Flagged observations</h2>");
    if result.flagged_observations.is_empty() {
        body.push_str("<p id=\"flagged\">None.</p>");
    } else {
        let rows: Vec<Vec<String>> = result
            .flagged_observations
            .iter()
            .map(|o| {
                vec![
                    esc(&o.group),
                    esc(o.exposure.as_deref().unwrap_or("")),
                    esc(o.point.as_deref().unwrap_or("")),
                    esc(o.component.as_deref().unwrap_or("")),
                    num(Some(o.normalized_residual), 2),
                    if o.removed {
                        "removed".into()
                    } else {
                        "reported".into()
                    },
                ]
            })
            .collect();
        body.push_str(&table(
            "flagged",
            &["group", "exposure", "point", "component", "w", "action"],
            &rows,
        ));
    }
    page(
        &format!("dgcal calibration report {}", result.flight_id),
        "flight",
        &body,
    )
}

/// What a reader must not overlook.
fn warnings(result: &AdjustmentResult) -> Vec<String> {
    let mut out = Vec::new();
    if !result.converged {
        out.push(format!(
            "The adjustment did not converge: {} ({} against {}).",
            result.convergence.reason, result.convergence.measured, result.convergence.threshold
        ));
    }
    if !result.sigma0_test.passed {
        out.push(format!(
            "σ0 = {:.3} fails the global test: the a priori sigmas do not fit this flight (the σ \
             above are scaled by σ0).",
            result.sigma0
        ));
    }
    let cc = &result.calibration_correlation;
    for (i, row) in cc.matrix.iter().enumerate() {
        for (j, rho) in row.iter().enumerate().skip(i + 1) {
            if rho.abs() > 0.9
                && let (Some(a), Some(b)) = (cc.names.get(i), cc.names.get(j))
            {
                out.push(format!(
                    "{a} and {b} correlate at ρ = {rho:.3}: not separable."
                ));
            }
        }
    }
    if !result.eo_differences.available {
        out.push("No control-only comparison (tables 2, 3) for this flight.".into());
    }
    if result.check_points.direct_georeferencing.points.is_empty() {
        out.push("No check points: the DG accuracy of this flight is unverified.".into());
    }
    out
}
