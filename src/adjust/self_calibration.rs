//! Additional parameters for self-calibration (conventions.md, "Self-calibration").
//!
//! Every model is linear in its parameters: (Δx, Δy) = Σₖ pₖ · fₖ(x̄, ȳ), with x̄, ȳ the measured
//! image coordinates reduced to the nominal principal point (mm). So the design row of one
//! observation is the basis values fₖ, and the parameters never couple to the other unknowns
//! through the model itself — only through the geometry.

use crate::flight::{SelfCalibrationChoice, SelfCalibrationSet};

const EBNER: [&str; 12] = [
    "b1", "b2", "b3", "b4", "b5", "b6", "b7", "b8", "b9", "b10", "b11", "b12",
];
const BROWN: [&str; 10] = ["dc", "dx0", "dy0", "k1", "k2", "k3", "p1", "p2", "b1", "b2"];

/// Parameter names of a set, in the order results report them.
pub fn parameter_names(set: SelfCalibrationSet) -> &'static [&'static str] {
    match set {
        SelfCalibrationSet::Ebner12 => &EBNER,
        SelfCalibrationSet::Brown => &BROWN,
        // Grün's 44 are not offered in this version; validation refuses the set by name.
        SelfCalibrationSet::Gruen44 => &[],
    }
}

/// One additional parameter: its set, its name and its index in the set.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    pub set: SelfCalibrationSet,
    pub name: &'static str,
    index: usize,
}

impl Term {
    /// `set.name`, as messages and correlation matrices name it.
    pub fn label(&self) -> String {
        format!("{}.{}", self.set.name(), self.name)
    }
}

/// The chosen terms of a flight, with the constants the basis functions need.
#[derive(Debug, Clone, PartialEq)]
pub struct SelfCalibrationModel {
    pub terms: Vec<Term>,
    /// Nominal principal distance c (mm), for Brown's Δc term.
    pub focal_length_mm: f64,
    /// Ebner grid spacing b (mm).
    pub ebner_b_mm: f64,
}

impl SelfCalibrationModel {
    pub fn new(choices: &[SelfCalibrationChoice], focal_length_mm: f64, ebner_b_mm: f64) -> Self {
        let mut terms = Vec::new();
        for choice in choices {
            for (index, name) in parameter_names(choice.set).iter().enumerate() {
                if choice.parameters.iter().any(|p| p == name) {
                    terms.push(Term {
                        set: choice.set,
                        name,
                        index,
                    });
                }
            }
        }
        Self {
            terms,
            focal_length_mm,
            ebner_b_mm,
        }
    }

    pub fn len(&self) -> usize {
        self.terms.len()
    }

    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// Basis values fₖ(x̄, ȳ) = ∂(Δx, Δy)/∂pₖ for every term, written into `out` (len = terms).
    pub fn basis(&self, xbar: f64, ybar: f64, out: &mut [(f64, f64)]) {
        for (term, slot) in self.terms.iter().zip(out.iter_mut()) {
            *slot = match term.set {
                SelfCalibrationSet::Ebner12 => ebner_basis(term.index, xbar, ybar, self.ebner_b_mm),
                SelfCalibrationSet::Brown => {
                    brown_basis(term.index, xbar, ybar, self.focal_length_mm)
                }
                SelfCalibrationSet::Gruen44 => (0.0, 0.0),
            };
        }
    }

    /// (Δx, Δy) in mm for parameter values `p` (same order as `terms`).
    pub fn correction(&self, xbar: f64, ybar: f64, p: &[f64]) -> (f64, f64) {
        let mut dx = 0.0;
        let mut dy = 0.0;
        for (term, value) in self.terms.iter().zip(p) {
            let (fx, fy) = match term.set {
                SelfCalibrationSet::Ebner12 => ebner_basis(term.index, xbar, ybar, self.ebner_b_mm),
                SelfCalibrationSet::Brown => {
                    brown_basis(term.index, xbar, ybar, self.focal_length_mm)
                }
                SelfCalibrationSet::Gruen44 => (0.0, 0.0),
            };
            dx += value * fx;
            dy += value * fy;
        }
        (dx, dy)
    }
}

/// Ebner (1976): ∂(Δx, Δy)/∂bₖ, with q(s) = s² − 2b²/3.
fn ebner_basis(index: usize, x: f64, y: f64, b: f64) -> (f64, f64) {
    let b2 = b * b;
    let qx = x * x - 2.0 * b2 / 3.0;
    let qy = y * y - 2.0 * b2 / 3.0;
    match index {
        0 => (x, -y),
        1 => (y, x),
        2 => (-(2.0 * x * x - 4.0 * b2 / 3.0), x * y),
        3 => (x * y, -(2.0 * y * y - 4.0 * b2 / 3.0)),
        4 => (qy, 0.0),
        5 => (0.0, qx),
        6 => (x * qy, 0.0),
        7 => (0.0, y * qx),
        8 => (y * qx, 0.0),
        9 => (0.0, x * qy),
        10 => (qx * qy, 0.0),
        11 => (0.0, qx * qy),
        _ => unreachable!("Ebner has 12 parameters"),
    }
}

/// Brown (1971) physical set: ∂(Δx, Δy)/∂(Δc, Δx0, Δy0, K1, K2, K3, P1, P2, B1, B2).
fn brown_basis(index: usize, x: f64, y: f64, c: f64) -> (f64, f64) {
    let r2 = x * x + y * y;
    match index {
        0 => (x / c, y / c),
        1 => (1.0, 0.0),
        2 => (0.0, 1.0),
        3 => (x * r2, y * r2),
        4 => (x * r2 * r2, y * r2 * r2),
        5 => (x * r2 * r2 * r2, y * r2 * r2 * r2),
        6 => (r2 + 2.0 * x * x, 2.0 * x * y),
        7 => (2.0 * x * y, r2 + 2.0 * y * y),
        8 => (x, 0.0),
        9 => (y, 0.0),
        _ => unreachable!("Brown has 10 parameters"),
    }
}

/// A term and the labels it is a linear combination of.
pub type Dependency = (String, Vec<String>);

/// Finds additional parameters that are linear combinations of earlier ones over the image
/// format (e.g. Ebner b1 with Brown Δc and B1): Gram–Schmidt on the basis functions sampled on
/// a 9 × 9 grid. Returns, for each dependent term, its label and the labels it depends on.
/// Memoised per (terms, c, b, format): a service adjusts the same camera day after day.
pub fn linear_dependencies(model: &SelfCalibrationModel, format_mm: [f64; 2]) -> Vec<Dependency> {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static MEMO: OnceLock<Mutex<HashMap<String, Vec<Dependency>>>> = OnceLock::new();
    let labels: Vec<String> = model.terms.iter().map(Term::label).collect();
    let key = format!(
        "{}|{:x}|{:x}|{:x}|{:x}",
        labels.join(","),
        model.focal_length_mm.to_bits(),
        model.ebner_b_mm.to_bits(),
        format_mm[0].to_bits(),
        format_mm[1].to_bits()
    );
    let memo = MEMO.get_or_init(Mutex::default);
    if let Some(found) = memo.lock().ok().and_then(|m| m.get(&key).cloned()) {
        return found;
    }
    let found = gram_schmidt_dependencies(model, format_mm);
    if let Ok(mut m) = memo.lock() {
        // A handful of cameras per service; bounded against anything else.
        if m.len() >= 256 {
            m.clear();
        }
        m.insert(key, found.clone());
    }
    found
}

fn gram_schmidt_dependencies(model: &SelfCalibrationModel, format_mm: [f64; 2]) -> Vec<Dependency> {
    let n = model.len();
    if n == 0 {
        return Vec::new();
    }
    let grid = 9;
    let mut columns: Vec<Vec<f64>> = vec![Vec::with_capacity(2 * grid * grid); n];
    let mut buf = vec![(0.0, 0.0); n];
    for i in 0..grid {
        for j in 0..grid {
            let x = format_mm[0] * (j as f64 / (grid - 1) as f64 - 0.5);
            let y = format_mm[1] * (i as f64 / (grid - 1) as f64 - 0.5);
            model.basis(x, y, &mut buf);
            for (k, (fx, fy)) in buf.iter().enumerate() {
                columns[k].push(*fx);
                columns[k].push(*fy);
            }
        }
    }
    let mut basis: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut out = Vec::new();
    for k in 0..n {
        let original_norm = columns[k].iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut v = columns[k].clone();
        let mut involved = Vec::new();
        for (idx, q) in &basis {
            let dot: f64 = v.iter().zip(q).map(|(a, b)| a * b).sum();
            if dot.abs() > 1e-9 * original_norm {
                involved.push(*idx);
            }
            for (a, b) in v.iter_mut().zip(q) {
                *a -= dot * b;
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm <= 1e-8 * original_norm.max(f64::MIN_POSITIVE) {
            out.push((
                model.terms[k].label(),
                involved.iter().map(|i| model.terms[*i].label()).collect(),
            ));
        } else {
            basis.push((k, v.into_iter().map(|x| x / norm).collect()));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(choices: &[(SelfCalibrationSet, &[&str])]) -> SelfCalibrationModel {
        let choices: Vec<SelfCalibrationChoice> = choices
            .iter()
            .map(|(set, names)| SelfCalibrationChoice {
                set: *set,
                parameters: if names.is_empty() {
                    parameter_names(*set)
                        .iter()
                        .map(|s| s.to_string())
                        .collect()
                } else {
                    names.iter().map(|s| s.to_string()).collect()
                },
            })
            .collect();
        SelfCalibrationModel::new(&choices, 305.0, 92.0)
    }

    #[test]
    fn full_ebner_and_full_brown_are_dependent_by_name() {
        let m = model(&[
            (SelfCalibrationSet::Ebner12, &[]),
            (SelfCalibrationSet::Brown, &[]),
        ]);
        let deps = linear_dependencies(&m, [230.0, 230.0]);
        assert!(!deps.is_empty());
        assert!(
            deps.iter().any(|(name, _)| name.starts_with("brown.")),
            "{deps:?}"
        );
    }

    #[test]
    fn each_set_alone_and_ebner_with_radial_are_independent() {
        for m in [
            model(&[(SelfCalibrationSet::Ebner12, &[])]),
            model(&[(SelfCalibrationSet::Brown, &[])]),
            model(&[
                (SelfCalibrationSet::Ebner12, &[]),
                (SelfCalibrationSet::Brown, &["k1", "k2", "dx0", "dy0"]),
            ]),
        ] {
            assert!(linear_dependencies(&m, [230.0, 230.0]).is_empty());
        }
    }

    #[test]
    fn ebner_is_zero_mean_over_the_grid_where_it_should_be() {
        // Ebner's polynomials are orthogonal over the 3 × 3 grid of spacing b: b5's q(ȳ) sums to
        // zero over ȳ ∈ {−b, 0, b}.
        let b: f64 = 92.0;
        let s: f64 = [-b, 0.0, b].iter().map(|y| y * y - 2.0 * b * b / 3.0).sum();
        assert!(s.abs() < 1e-9);
    }

    #[test]
    fn correction_is_linear_in_the_parameters() {
        let m = model(&[(SelfCalibrationSet::Brown, &[])]);
        let p: Vec<f64> = (0..m.len()).map(|k| 1e-6 * (k as f64 + 1.0)).collect();
        let (dx, dy) = m.correction(40.0, -70.0, &p);
        let (dx2, dy2) = m.correction(40.0, -70.0, &p.iter().map(|v| 2.0 * v).collect::<Vec<_>>());
        assert!((dx2 - 2.0 * dx).abs() < 1e-15 && (dy2 - 2.0 * dy).abs() < 1e-15);
    }
}
