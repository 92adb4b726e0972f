//! Metashape's frame-camera calibration, `<calibration>` as the calibration XML and the
//! project's sensors hold it, converted to and from dgcal's camera and Brown set.
//!
//! Metashape's model (Metashape manual, appendix "Camera models"; glimpse `agisoft.py`):
//! camera x right, y down, z forward; for a point (X, Y, Z), `x = X/Z`, `y = Y/Z`,
//! `r² = x² + y²`,
//! ```text
//! x' = x(1 + K1r² + K2r⁴ + K3r⁶ + K4r⁸) + P1(r² + 2x²) + 2P2·xy
//! y' = y(1 + K1r² + K2r⁴ + K3r⁶ + K4r⁸) + P2(r² + 2y²) + 2P1·xy
//! u = w/2 + cx + x'(f + b1) + y'·b2        v = h/2 + cy + y'·f
//! ```
//! in pixels with the origin at the image's top-left corner. f, cx, cy, b1, b2 are pixels; f is
//! fy and b1 = fx − fy. **P1 and P2 are swapped against OpenCV's p1, p2** (Metashape P1 is
//! OpenCV p2). Documents before version 1.4 (PhotoScan, Agisoft Lens) write `fx`, `fy`, `skew`
//! and **absolute** `cx`, `cy` from the top-left corner (DBAT `loadpsz.m`); a `<fx>` element
//! marks that convention. Their P1, P2 are read in the same order as 1.4's (unverified: the
//! sample projects have zero decentring).
//!
//! dgcal's Brown set is a *correction* model evaluated at the measured coordinates
//! (conventions.md), Metashape's an *added* distortion of the ideal ones: they are not exactly
//! convertible. [`MetashapeCalibration::to_brown`] refits Brown on a 21 × 21 grid over the
//! format by least squares and [`MetashapeCalibration::from_dgcal`] fits Metashape's
//! parameters to a dgcal self-calibration the same way; both report the refit residual, so a
//! conversion error is never mistaken for drift. To first order `K1_dgcal ≈ K1/c²`,
//! `P1_dgcal ≈ P1/c`, `P2_dgcal ≈ −P2/c` (y flips), `B1 ≈ b1/f`, c = f·pixel, x0 = cx·pixel,
//! y0 = −cy·pixel.

use nalgebra::{DMatrix, DVector};
use roxmltree::{Document, Node};

use super::super::error::FormatError;
use super::super::parts::PixelGrid;
use super::super::xml;
use crate::adjust::self_calibration::{SelfCalibrationModel, parameter_names};
use crate::flight::{CameraDocument, SelfCalibrationChoice, SelfCalibrationSet};

/// A calibration in Metashape's 1.4+ convention.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MetashapeCalibration {
    pub width: f64,
    pub height: f64,
    pub f: f64,
    /// From the image centre (pixels).
    pub cx: f64,
    pub cy: f64,
    pub b1: f64,
    pub b2: f64,
    pub k: [f64; 4],
    pub p: [f64; 2],
}

/// dgcal's view of a Metashape calibration: the camera, its pixel grid and the Brown
/// parameters refitted to Metashape's distortion, with the refit residual.
#[derive(Debug, Clone, PartialEq)]
pub struct BrownRefit {
    pub camera: CameraDocument,
    pub grid: PixelGrid,
    /// Brown parameters (conventions.md names and units).
    pub parameters: Vec<(&'static str, f64)>,
    pub rms_um: f64,
    pub max_um: f64,
}

const GRID: usize = 21;

impl MetashapeCalibration {
    /// Pixel position of normalised camera coordinates (x right, y down).
    pub fn project(&self, x: f64, y: f64) -> [f64; 2] {
        let [k1, k2, k3, k4] = self.k;
        let [p1, p2] = self.p;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)));
        let xd = x * radial + p1 * (r2 + 2.0 * x * x) + 2.0 * p2 * x * y;
        let yd = y * radial + p2 * (r2 + 2.0 * y * y) + 2.0 * p1 * x * y;
        [
            self.width / 2.0 + self.cx + xd * (self.f + self.b1) + yd * self.b2,
            self.height / 2.0 + self.cy + yd * self.f,
        ]
    }

    /// Normalised camera coordinates of a pixel position (Newton on [`Self::project`]).
    pub fn unproject(&self, u: f64, v: f64) -> [f64; 2] {
        let mut y = (v - self.height / 2.0 - self.cy) / self.f;
        let mut x = (u - self.width / 2.0 - self.cx - y * self.b2) / (self.f + self.b1);
        for _ in 0..20 {
            let p = self.project(x, y);
            let (ru, rv) = (p[0] - u, p[1] - v);
            if ru.abs() < 1e-10 && rv.abs() < 1e-10 {
                break;
            }
            let h = 1e-7;
            let px = self.project(x + h, y);
            let py = self.project(x, y + h);
            let (a, b) = ((px[0] - p[0]) / h, (py[0] - p[0]) / h);
            let (c, d) = ((px[1] - p[1]) / h, (py[1] - p[1]) / h);
            let det = a * d - b * c;
            x -= (d * ru - b * rv) / det;
            y -= (-c * ru + a * rv) / det;
        }
        [x, y]
    }

    /// Whether any distortion or affinity term is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.b1 != 0.0 || self.b2 != 0.0 || self.k.iter().chain(&self.p).any(|v| *v != 0.0)
    }

    /// The pixel where an ideal pinhole camera of focal length f would see what this
    /// calibration images at (u, v): Metashape's distortion and affinity removed.
    pub fn ideal_pixel(&self, u: f64, v: f64) -> [f64; 2] {
        let [x, y] = self.unproject(u, v);
        [
            self.width / 2.0 + self.cx + x * self.f,
            self.height / 2.0 + self.cy + y * self.f,
        ]
    }

    /// dgcal's camera: c = f·pixel, principal point (cx·pixel, −cy·pixel), format w × h pixels.
    pub fn camera(&self, id: &str, pixel_mm: f64) -> (CameraDocument, PixelGrid) {
        let grid = PixelGrid {
            width: self.width,
            height: self.height,
            pixel_mm,
        };
        (
            CameraDocument {
                id: id.to_string(),
                focal_length_mm: self.f * pixel_mm,
                principal_point_mm: [self.cx * pixel_mm, -self.cy * pixel_mm],
                format_mm: grid.format_mm(),
                ebner_b_mm: None,
            },
            grid,
        )
    }

    /// Reads `<calibration>` (standalone or a sensor's), either convention (module doc).
    pub fn from_element(
        file: &str,
        doc: &Document<'_>,
        node: Node<'_, '_>,
    ) -> Result<Self, FormatError> {
        let (width, height) = match xml::child(node, "resolution") {
            Some(r) => (
                required_attr(file, doc, r, "width")?,
                required_attr(file, doc, r, "height")?,
            ),
            None => (
                required_f64(file, doc, node, "width")?,
                required_f64(file, doc, node, "height")?,
            ),
        };
        if let Some(projection) = xml::child(node, "projection") {
            let p = projection.text().unwrap_or("").trim();
            if p != "frame" {
                return Err(xml::error(
                    file,
                    doc,
                    projection,
                    format!("expected projection `frame`, found {p:?}"),
                ));
            }
        }
        let opt = |name: &str| xml::child_f64(file, doc, node, name).map(|v| v.unwrap_or(0.0));
        let k = [opt("k1")?, opt("k2")?, opt("k3")?, opt("k4")?];
        let p = [opt("p1")?, opt("p2")?];
        let cal = if xml::child(node, "fx").is_some() {
            let fx = required_f64(file, doc, node, "fx")?;
            let fy = required_f64(file, doc, node, "fy")?;
            Self {
                width,
                height,
                f: fy,
                cx: required_f64(file, doc, node, "cx")? - width / 2.0,
                cy: required_f64(file, doc, node, "cy")? - height / 2.0,
                b1: fx - fy,
                b2: opt("skew")?,
                k,
                p,
            }
        } else {
            Self {
                width,
                height,
                f: required_f64(file, doc, node, "f")?,
                cx: opt("cx")?,
                cy: opt("cy")?,
                b1: opt("b1")?,
                b2: opt("b2")?,
                k,
                p,
            }
        };
        if cal.f <= 0.0 || cal.width <= 0.0 || cal.height <= 0.0 {
            return Err(xml::error(
                file,
                doc,
                node,
                "expected positive f, width and height",
            ));
        }
        Ok(cal)
    }

    /// Reads a calibration XML file.
    pub fn read(file: &str, bytes: &[u8]) -> Result<Self, FormatError> {
        let text = super::super::text::as_text(file, bytes)?;
        let doc = xml::parse(file, text)?;
        let root = doc.root_element();
        if root.tag_name().name() != "calibration" {
            return Err(xml::error(
                file,
                &doc,
                root,
                "expected the root element <calibration>",
            ));
        }
        Self::from_element(file, &doc, root)
    }

    /// The calibration XML (1.4+ convention), with `comment` (the refit residual) before it.
    pub fn write(&self, comment: &str) -> String {
        let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        if !comment.is_empty() {
            s.push_str(&format!("<!-- {} -->\n", comment.replace("--", "- -")));
        }
        s.push_str("<calibration>\n  <projection>frame</projection>\n");
        s.push_str(&format!(
            "  <width>{}</width>\n  <height>{}</height>\n",
            self.width, self.height
        ));
        for (name, v) in [
            ("f", self.f),
            ("cx", self.cx),
            ("cy", self.cy),
            ("b1", self.b1),
            ("b2", self.b2),
            ("k1", self.k[0]),
            ("k2", self.k[1]),
            ("k3", self.k[2]),
            ("k4", self.k[3]),
            ("p1", self.p[0]),
            ("p2", self.p[1]),
        ] {
            s.push_str(&format!("  <{name}>{v:e}</{name}>\n"));
        }
        s.push_str("</calibration>\n");
        s
    }

    /// Grid of measured image points (mm from the nominal principal point) over the format.
    fn grid_points(format_mm: [f64; 2]) -> Vec<[f64; 2]> {
        let mut out = Vec::with_capacity(GRID * GRID);
        for i in 0..GRID {
            for j in 0..GRID {
                let s = |k: usize, extent: f64| extent * (k as f64 / (GRID - 1) as f64 - 0.5);
                out.push([s(j, format_mm[0]), s(i, format_mm[1])]);
            }
        }
        out
    }

    /// dgcal's camera and the Brown set refitted to this calibration (module doc).
    pub fn to_brown(&self, id: &str, pixel_mm: f64) -> BrownRefit {
        let (camera, grid) = self.camera(id, pixel_mm);
        let c = camera.focal_length_mm;
        let model = brown_model(c);
        let n = model.len();
        let pp = camera.principal_point_mm;
        // Measured points: the images of a grid of ideal points.
        let mut rows = Vec::new();
        for [xu, yu] in Self::grid_points(camera.format_mm) {
            let px = self.project(xu / c, -yu / c);
            let m = grid.to_mm(px);
            let (xbar, ybar) = (m[0] - pp[0], m[1] - pp[1]);
            rows.push((xbar, ybar, xbar - xu, ybar - yu));
        }
        let mut a = DMatrix::zeros(2 * rows.len(), n);
        let mut b = DVector::zeros(2 * rows.len());
        let mut basis = vec![(0.0, 0.0); n];
        for (r, (xbar, ybar, dx, dy)) in rows.iter().enumerate() {
            model.basis(*xbar, *ybar, &mut basis);
            for k in 0..n {
                a[(2 * r, k)] = basis[k].0;
                a[(2 * r + 1, k)] = basis[k].1;
            }
            b[2 * r] = *dx;
            b[2 * r + 1] = *dy;
        }
        let values = least_squares(&a, &b);
        let residual = &a * &values - &b;
        let (rms, max) = rms_max(residual.as_slice());
        BrownRefit {
            camera,
            grid,
            parameters: parameter_names(SelfCalibrationSet::Brown)
                .iter()
                .copied()
                .zip(values.iter().copied())
                .collect(),
            rms_um: rms * 1e3,
            max_um: max * 1e3,
        }
    }

    /// Metashape's parameters fitted to dgcal's camera and self-calibration correction
    /// `correction(x̄, ȳ) → (Δx, Δy)` (mm); returns the calibration and the residual
    /// (RMS, max) in pixels.
    pub fn from_dgcal(
        camera: &CameraDocument,
        grid: PixelGrid,
        correction: impl Fn(f64, f64) -> (f64, f64),
    ) -> (Self, f64, f64) {
        let c = camera.focal_length_mm;
        let pp = camera.principal_point_mm;
        let ps = grid.pixel_mm;
        let targets: Vec<([f64; 2], [f64; 2])> = Self::grid_points(camera.format_mm)
            .into_iter()
            .map(|[xbar, ybar]| {
                let (dx, dy) = correction(xbar, ybar);
                let ideal = [(xbar - dx) / c, -(ybar - dy) / c];
                (ideal, grid.to_pixel([pp[0] + xbar, pp[1] + ybar]))
            })
            .collect();
        let unpack = |q: &[f64]| Self {
            width: grid.width,
            height: grid.height,
            f: q[0],
            cx: q[1],
            cy: q[2],
            b1: q[3],
            b2: q[4],
            k: [q[5], q[6], q[7], 0.0],
            p: [q[8], q[9]],
        };
        let residuals = |q: &[f64]| -> Vec<f64> {
            let cal = unpack(q);
            targets
                .iter()
                .flat_map(|(ideal, px)| {
                    let m = cal.project(ideal[0], ideal[1]);
                    [m[0] - px[0], m[1] - px[1]]
                })
                .collect()
        };
        let mut q = vec![
            c / ps,
            pp[0] / ps,
            -pp[1] / ps,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ];
        let steps = [1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6, 1e-8, 1e-8];
        for _ in 0..6 {
            let r0 = DVector::from_vec(residuals(&q));
            let mut j = DMatrix::zeros(r0.len(), q.len());
            for k in 0..q.len() {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[k] += steps[k];
                qm[k] -= steps[k];
                let (rp, rm) = (residuals(&qp), residuals(&qm));
                for i in 0..r0.len() {
                    j[(i, k)] = (rp[i] - rm[i]) / (2.0 * steps[k]);
                }
            }
            let delta = least_squares(&j, &(-r0));
            for k in 0..q.len() {
                q[k] += delta[k];
            }
        }
        let (rms, max) = rms_max(&residuals(&q));
        (unpack(&q), rms, max)
    }
}

/// The full Brown model with nominal c.
pub fn brown_model(c: f64) -> SelfCalibrationModel {
    let names = parameter_names(SelfCalibrationSet::Brown);
    SelfCalibrationModel::new(
        &[SelfCalibrationChoice {
            set: SelfCalibrationSet::Brown,
            parameters: names.iter().map(|s| s.to_string()).collect(),
        }],
        c,
        1.0,
    )
}

/// Least squares with Jacobi column scaling, rank-revealing through the SVD.
fn least_squares(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let scale: Vec<f64> = (0..a.ncols())
        .map(|k| {
            let n = a.column(k).norm();
            if n > 0.0 { 1.0 / n } else { 1.0 }
        })
        .collect();
    let mut scaled = a.clone();
    for k in 0..a.ncols() {
        scaled.column_mut(k).scale_mut(scale[k]);
    }
    let svd = scaled.svd(true, true);
    let x = svd
        .solve(b, 1e-12)
        .unwrap_or_else(|_| DVector::zeros(a.ncols()));
    DVector::from_iterator(a.ncols(), x.iter().zip(&scale).map(|(v, s)| v * s))
}

fn rms_max(v: &[f64]) -> (f64, f64) {
    // Per point: the 2-D residual length.
    let pts: Vec<f64> = v
        .chunks(2)
        .map(|p| p[0].hypot(p.get(1).copied().unwrap_or(0.0)))
        .collect();
    let rms = (pts.iter().map(|d| d * d).sum::<f64>() / pts.len().max(1) as f64).sqrt();
    (rms, pts.iter().copied().fold(0.0, f64::max))
}

fn required_f64(
    file: &str,
    doc: &Document<'_>,
    node: Node<'_, '_>,
    name: &str,
) -> Result<f64, FormatError> {
    xml::child_f64(file, doc, node, name)?
        .ok_or_else(|| xml::error(file, doc, node, format!("expected a <{name}> element")))
}

fn required_attr(
    file: &str,
    doc: &Document<'_>,
    node: Node<'_, '_>,
    name: &str,
) -> Result<f64, FormatError> {
    xml::attr_f64(file, doc, node, name)?
        .ok_or_else(|| xml::error(file, doc, node, format!("expected attribute {name}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> MetashapeCalibration {
        MetashapeCalibration {
            width: 8000.0,
            height: 6000.0,
            f: 16000.0,
            cx: 12.5,
            cy: -7.25,
            b1: 0.8,
            b2: -0.3,
            k: [-0.04, 0.01, -0.002, 0.0],
            p: [2e-5, -1e-5],
        }
    }

    #[test]
    fn unproject_inverts_project() {
        let c = sample();
        for (x, y) in [(0.1, -0.12), (-0.24, 0.18), (0.0, 0.0)] {
            let px = c.project(x, y);
            let back = c.unproject(px[0], px[1]);
            assert!((back[0] - x).abs() < 1e-12 && (back[1] - y).abs() < 1e-12);
        }
    }

    #[test]
    fn xml_round_trip_and_the_pre_1_4_convention() {
        let c = sample();
        let back = MetashapeCalibration::read("c.xml", c.write("test").as_bytes()).unwrap();
        assert_eq!(back, c);
        // PhotoScan 1.2: fx, fy and absolute cx, cy (the SXB project's initial calibration).
        let old = "<calibration type=\"frame\" class=\"initial\"><resolution width=\"8858\" \
                   height=\"12996\"/><fx>20656.5</fx><fy>20656.5</fy><cx>4430</cx><cy>6468</cy>\
                   </calibration>";
        let c = MetashapeCalibration::read("old.xml", old.as_bytes()).unwrap();
        assert_eq!((c.f, c.cx, c.cy, c.b1), (20656.5, 1.0, -30.0, 0.0));
        let (cam, _) = c.camera("sxb", 0.006);
        // c = 20656.5 px · 6 µm; principal point 1 px right of and 30 px above the centre.
        assert!((cam.focal_length_mm - 123.939).abs() < 1e-9);
        assert!((cam.principal_point_mm[0] - 0.006).abs() < 1e-12);
        assert!((cam.principal_point_mm[1] - 0.18).abs() < 1e-12);
    }

    #[test]
    fn brown_refit_follows_the_first_order_relations_and_swaps_p1_p2() {
        // Only P1 (Metashape) set: dgcal's P1 ≈ P1/c and P2 ≈ 0; only P2: dgcal P2 ≈ −P2/c.
        let ps = 0.005;
        let mut c = MetashapeCalibration {
            width: 8000.0,
            height: 6000.0,
            f: 16000.0,
            ..Default::default()
        };
        let cmm = c.f * ps;
        c.p = [1e-4, 0.0];
        let fit = c.to_brown("x", ps);
        let get = |f: &BrownRefit, n: &str| f.parameters.iter().find(|p| p.0 == n).unwrap().1;
        assert!(
            (get(&fit, "p1") / (1e-4 / cmm) - 1.0).abs() < 0.02,
            "{:?}",
            fit.parameters
        );
        assert!(get(&fit, "p2").abs() < 0.02 * 1e-4 / cmm);
        c.p = [0.0, 1e-4];
        let fit = c.to_brown("x", ps);
        assert!(
            (get(&fit, "p2") / (-1e-4 / cmm) - 1.0).abs() < 0.02,
            "{:?}",
            fit.parameters
        );
        // Radial: K1 ≈ k1/c².
        c.p = [0.0, 0.0];
        c.k = [-0.02, 0.0, 0.0, 0.0];
        let fit = c.to_brown("x", ps);
        assert!(
            (get(&fit, "k1") / (-0.02 / (cmm * cmm)) - 1.0).abs() < 0.05,
            "{:?}",
            fit.parameters
        );
        assert!(fit.rms_um < 1.0, "refit residual {} µm", fit.rms_um);
    }

    #[test]
    fn a_dgcal_calibration_written_as_metashape_and_read_back_reproduces_it() {
        let c = sample();
        let ps = 0.005;
        let fit = c.to_brown("x", ps);
        let model = brown_model(fit.camera.focal_length_mm);
        let values: Vec<f64> = fit.parameters.iter().map(|p| p.1).collect();
        let (back, rms_px, _) = MetashapeCalibration::from_dgcal(&fit.camera, fit.grid, |x, y| {
            model.correction(x, y, &values)
        });
        // The two refits together stay below a tenth of a pixel here, and f, cx, cy come back.
        assert!(rms_px < 0.1, "{rms_px}");
        assert!(
            (back.f - c.f).abs() < 1.0
                && (back.cx - c.cx).abs() < 0.5
                && (back.cy - c.cy).abs() < 0.5,
            "{back:?}"
        );
        assert!((back.k[0] / c.k[0] - 1.0).abs() < 0.05, "{back:?}");
    }
}
