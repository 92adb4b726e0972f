//! How much of the per-point section a result carries (issue 14): every object point (`all`,
//! what a calibration flight wants), a summary (`summary`: counts, σ statistics and the worst
//! points, what a mission block of tens of thousands of points wants), or nothing (`none`).
//! The adjustment itself is the same; only the result document is shortened, and it says so
//! (`object_points_detail`), so that an empty `object_points` is never mistaken for a block
//! without points.

use serde::{Deserialize, Serialize};

use super::result::{AdjustmentResult, ObjectPointResult};

/// The per-point detail of a result document.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointsDetail {
    /// `object_points` lists every point (the default for calibration flights).
    All,
    /// `object_points` is empty and `object_point_summary` summarises them.
    Summary,
    /// Neither.
    None,
}

impl PointsDetail {
    /// The names, as the CLI and the HTTP query take them.
    pub const NAMES: [&'static str; 3] = ["all", "summary", "none"];

    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "all" => Some(Self::All),
            "summary" => Some(Self::Summary),
            "none" => Some(Self::None),
            _ => None,
        }
    }

    /// `all` up to `AUTO_ALL_MAX` object points, `summary` beyond (the CLI's `auto`).
    pub fn auto(points: usize) -> Self {
        if points <= AUTO_ALL_MAX {
            Self::All
        } else {
            Self::Summary
        }
    }
}

/// The largest block whose points `auto` lists one by one: a calibration flight has hundreds,
/// a mission block tens of thousands (its point list was half of a 37 MB result).
pub const AUTO_ALL_MAX: usize = 10_000;

/// How many of the least precise points a summary names.
pub const WORST_POINTS: usize = 10;

/// The object points in brief.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPointSummary {
    pub n: usize,
    pub control: usize,
    pub check: usize,
    pub tie: usize,
    /// Root mean square of the points' σ per axis [X, Y, Z] (m); `null` without points.
    pub sigma_rms_m: Option<[f64; 3]>,
    /// The largest σ per axis (m).
    pub sigma_max_m: Option<[f64; 3]>,
    /// Rays per point: fewest, mean, most.
    pub rays_min: Option<usize>,
    pub rays_mean: Option<f64>,
    pub rays_max: Option<usize>,
    /// The points of largest |σ| (the norm of `sigma_m`), worst first, at most
    /// [`WORST_POINTS`].
    pub worst: Vec<ObjectPointResult>,
}

impl ObjectPointSummary {
    /// The summary of `points`: RMS σ_a = sqrt(Σ σ_a² / n) per axis a.
    pub fn of(points: &[ObjectPointResult]) -> Self {
        let n = points.len();
        let count = |role: &str| points.iter().filter(|p| p.role == role).count();
        let some = n > 0;
        let sigma_rms_m = some.then(|| {
            [0, 1, 2].map(|a| {
                (points.iter().map(|p| p.sigma_m[a].powi(2)).sum::<f64>() / n as f64).sqrt()
            })
        });
        let sigma_max_m = some
            .then(|| [0, 1, 2].map(|a| points.iter().map(|p| p.sigma_m[a]).fold(0.0, f64::max)));
        // Worst first by |σ|²; ties in input order, so the summary is reproducible. Only the
        // worst few are sorted: a mission block has a hundred thousand points.
        let mut order: Vec<(usize, f64)> = points
            .iter()
            .map(|p| p.sigma_m.iter().map(|s| s * s).sum::<f64>())
            .enumerate()
            .collect();
        let worst_first =
            |a: &(usize, f64), b: &(usize, f64)| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0));
        if order.len() > WORST_POINTS {
            order.select_nth_unstable_by(WORST_POINTS, worst_first);
            order.truncate(WORST_POINTS);
        }
        order.sort_by(worst_first);
        Self {
            n,
            control: count("control"),
            check: count("check"),
            tie: count("tie"),
            sigma_rms_m,
            sigma_max_m,
            rays_min: points.iter().map(|p| p.rays).min(),
            rays_mean: some.then(|| points.iter().map(|p| p.rays).sum::<usize>() as f64 / n as f64),
            rays_max: points.iter().map(|p| p.rays).max(),
            worst: order.into_iter().map(|(i, _)| points[i].clone()).collect(),
        }
    }
}

/// Shortens `result`'s per-point section to `detail` (`all` leaves it as it is).
pub fn apply(result: &mut AdjustmentResult, detail: PointsDetail) {
    if detail == PointsDetail::All {
        return;
    }
    let points = std::mem::take(&mut result.object_points);
    result.object_point_summary =
        (detail == PointsDetail::Summary).then(|| ObjectPointSummary::of(&points));
    result.object_points_detail = Some(detail);
}

/// The same on a stored result document (JSON text), for results read back through the API:
/// only the per-point keys change, everything else stays byte for byte as its value was.
pub fn apply_to_json(json: &str, detail: PointsDetail) -> Result<String, serde_json::Error> {
    if detail == PointsDetail::All {
        return Ok(json.to_string());
    }
    let mut value: serde_json::Map<String, serde_json::Value> = serde_json::from_str(json)?;
    let listed = value.insert("object_points".into(), serde_json::Value::Array(Vec::new()));
    let kept = value.remove("object_point_summary");
    if detail == PointsDetail::Summary {
        let points: Vec<ObjectPointResult> = match listed {
            Some(v) => serde_json::from_value(v)?,
            None => Vec::new(),
        };
        // A stored result already shortened keeps the summary it has.
        let summary = match kept {
            Some(summary) if points.is_empty() => summary,
            _ => serde_json::to_value(ObjectPointSummary::of(&points))?,
        };
        value.insert("object_point_summary".into(), summary);
    }
    value.insert("object_points_detail".into(), serde_json::to_value(detail)?);
    serde_json::to_string(&value)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(id: &str, role: &str, sigma: [f64; 3], rays: usize) -> ObjectPointResult {
        ObjectPointResult {
            id: id.into(),
            role: role.into(),
            xyz: [1.0, 2.0, 3.0],
            sigma_m: sigma,
            rays,
            xyz_crs: None,
        }
    }

    fn points() -> Vec<ObjectPointResult> {
        vec![
            point("c1", "control", [0.01, 0.02, 0.02], 6),
            point("t1", "tie", [0.03, 0.04, 0.12], 2),
            point("t2", "tie", [0.02, 0.02, 0.05], 4),
            point("k1", "check", [0.01, 0.01, 0.03], 9),
        ]
    }

    #[test]
    fn a_summary_counts_roles_and_names_the_least_precise_points_first() {
        let s = ObjectPointSummary::of(&points());
        assert_eq!((s.n, s.control, s.check, s.tie), (4, 1, 1, 2));
        let rms_x = ((0.01f64.powi(2) * 2.0 + 0.03f64.powi(2) + 0.02f64.powi(2)) / 4.0).sqrt();
        let rms = s.sigma_rms_m.unwrap();
        assert!((rms[0] - rms_x).abs() < 1e-15, "{rms:?}");
        assert_eq!(s.sigma_max_m.unwrap(), [0.03, 0.04, 0.12]);
        assert_eq!((s.rays_min, s.rays_max), (Some(2), Some(9)));
        assert_eq!(s.rays_mean, Some(5.25));
        let worst: Vec<&str> = s.worst.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(worst, ["t1", "t2", "k1", "c1"]);
        let empty = ObjectPointSummary::of(&[]);
        assert_eq!(
            (empty.n, empty.sigma_rms_m, empty.rays_mean),
            (0, None, None)
        );
    }

    #[test]
    fn the_summary_keeps_only_the_worst_points() {
        let many: Vec<_> = (0..25)
            .map(|i| point(&format!("p{i}"), "tie", [0.001 * f64::from(i); 3], 3))
            .collect();
        let s = ObjectPointSummary::of(&many);
        assert_eq!(s.worst.len(), WORST_POINTS);
        assert_eq!(s.worst[0].id, "p24");
        assert_eq!(s.worst[WORST_POINTS - 1].id, "p15");
    }

    #[test]
    fn stored_results_are_shortened_on_the_way_out_and_say_so() {
        let stored = serde_json::json!({
            "flight_id": "f", "sigma0": 1.02, "object_points": points(), "exposures": [1, 2]
        })
        .to_string();
        assert_eq!(apply_to_json(&stored, PointsDetail::All).unwrap(), stored);
        let summary: serde_json::Value =
            serde_json::from_str(&apply_to_json(&stored, PointsDetail::Summary).unwrap()).unwrap();
        assert_eq!(summary["object_points"], serde_json::json!([]));
        assert_eq!(summary["object_points_detail"], "summary");
        assert_eq!(summary["object_point_summary"]["n"], 4);
        assert_eq!(summary["object_point_summary"]["worst"][0]["id"], "t1");
        assert_eq!(summary["sigma0"], 1.02);
        assert_eq!(summary["exposures"], serde_json::json!([1, 2]));
        let none: serde_json::Value =
            serde_json::from_str(&apply_to_json(&stored, PointsDetail::None).unwrap()).unwrap();
        assert_eq!(none["object_points_detail"], "none");
        assert!(none.get("object_point_summary").is_none());
        // Shortening a shortened result keeps its summary (the points are gone).
        let again: serde_json::Value = serde_json::from_str(
            &apply_to_json(&summary.to_string(), PointsDetail::Summary).unwrap(),
        )
        .unwrap();
        assert_eq!(again["object_point_summary"]["n"], 4);
    }

    #[test]
    fn names_parse_and_auto_lists_calibration_blocks_in_full() {
        for name in PointsDetail::NAMES {
            let detail = PointsDetail::parse(name).unwrap();
            assert_eq!(serde_json::to_value(detail).unwrap(), name);
        }
        assert_eq!(PointsDetail::parse("some"), None);
        assert_eq!(PointsDetail::auto(400), PointsDetail::All);
        assert_eq!(PointsDetail::auto(AUTO_ALL_MAX + 1), PointsDetail::Summary);
    }
}
