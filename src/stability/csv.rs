//! CSV rendering of the report's days (RFC 4180: comma-separated, CRLF, fields with commas,
//! quotes or line breaks quoted), one row per day, for spreadsheets and `Accept: text/csv`.

use std::fmt::Write;

use super::report::StabilityReport;

/// The header; `{u}` is the report's angle unit, so that every column says its unit.
const HEADER: &str = "day,flights,segment,omega_{u},omega_sigma_{u},phi_{u},phi_sigma_{u},\
kappa_{u},kappa_sigma_{u},eo_std_x_m,eo_std_y_m,eo_std_z_m,eo_std_omega_{u},eo_std_phi_{u},\
eo_std_kappa_{u},sigma0,c0_m,dg_forecast_x_m,dg_forecast_y_m,dg_forecast_z_m,chi2,excluded,flags,\
review_reason";

fn field(out: &mut String, value: &str) {
    if value.contains([',', '"', '\n', '\r']) {
        out.push('"');
        out.push_str(&value.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(value);
    }
}

fn number(out: &mut String, value: Option<f64>) {
    if let Some(v) = value {
        // Shortest round-trip representation: nothing lost in the export.
        let _ = write!(out, "{v}");
    }
}

/// The report's days as CSV; angles in the report's unit, named in each angle column's header
/// (`omega_arcsec`).
pub fn render_csv(report: &StabilityReport) -> String {
    let mut out = String::with_capacity(200 * (report.days.len() + 1));
    out.push_str(&HEADER.replace("{u}", &report.angle_unit));
    out.push_str("\r\n");
    for day in &report.days {
        let _ = write!(out, "{},", day.day.format("%Y-%m-%d"));
        field(&mut out, &day.flights.join("+"));
        let _ = write!(out, ",{}", day.segment);
        for angle in day.boresight.as_array() {
            out.push(',');
            number(&mut out, Some(angle.value));
            out.push(',');
            number(&mut out, angle.sigma);
        }
        for v in [day.eo_std_position_m, day.eo_std_attitude] {
            for i in 0..3 {
                out.push(',');
                number(&mut out, v.map(|v| v[i]));
            }
        }
        out.push(',');
        number(&mut out, day.sigma0);
        out.push(',');
        number(&mut out, day.position_offset[2].map(|o| o.value));
        for i in 0..3 {
            out.push(',');
            number(&mut out, day.dg_forecast_rms_m.map(|v| v[i]));
        }
        out.push(',');
        number(&mut out, day.change.chi2);
        let _ = write!(out, ",{},", day.excluded);
        let kinds: Vec<String> = day
            .flags
            .iter()
            .map(|f| format!("{}:{}", f.kind.as_str(), f.parameter))
            .collect();
        field(&mut out, &kinds.join(";"));
        out.push(',');
        field(
            &mut out,
            day.review.as_ref().map_or("", |r| r.reason.as_str()),
        );
        out.push_str("\r\n");
    }
    out
}
