//! Residuals and Jacobians of every observation type, whitened by their sigmas (seed paper,
//! equation 4: image coordinates, GNSS/INS observed unknowns, control points).
//!
//! Residual = (model − observed) / (σ · √variance_factor). Jacobian blocks:
//! image `d(xy)/d(exposure)`: 2×6 (X0, body ω φ κ), `d(xy)/d(point)`: 2×3, globals 2×1 each;
//! GNSS `d(X̃0)/d(exposure)`: 3×6; INS `d(att)/d(exposure)`: 3×6; control `d/d(point)`: 3×3.

use nalgebra::{Matrix2x3, Matrix2x6, Matrix3, Matrix3x6, Vector2, Vector3};

use super::collinearity::d_xy_d_uvw;
use super::problem::{
    GROUP_CONTROL, GROUP_GNSS, GROUP_IMAGE, GROUP_INS, ObservationGroup, Problem,
};
use super::rotation::{angle_difference, rotation, rotation_partials};

/// The current values of all unknowns, object coordinates reduced by `Problem::origin`.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub centres: Vec<Vector3<f64>>,
    /// Body attitude (ω_B, φ_B, κ_B), radians.
    pub body: Vec<[f64; 3]>,
    pub points: Vec<Vector3<f64>>,
    pub globals: Vec<f64>,
}

/// Image globals: boresight (3) and self-calibration terms (at most 22 with Ebner + Brown).
pub const MAX_IMAGE_GLOBALS: usize = 3 + 22;

/// One image observation linearised.
#[derive(Debug, Clone)]
pub struct ImageRow {
    pub r: Vector2<f64>,
    pub j_exposure: Matrix2x6<f64>,
    pub j_point: Matrix2x3<f64>,
    /// (global index, column) pairs; `n_globals` valid.
    pub j_globals: [(usize, Vector2<f64>); MAX_IMAGE_GLOBALS],
    pub n_globals: usize,
}

/// One GNSS, INS or control observation linearised (3 rows).
#[derive(Debug, Clone)]
pub struct PriorRow {
    pub group: ObservationGroup,
    pub exposure: Option<usize>,
    pub point: Option<usize>,
    pub r: Vector3<f64>,
    pub j_exposure: Matrix3x6<f64>,
    pub j_point: Matrix3<f64>,
    pub j_globals: Vec<(usize, Vector3<f64>)>,
}

impl State {
    pub fn boresight(&self, problem: &Problem) -> [f64; 3] {
        match problem.boresight {
            Some(b) => [self.globals[b], self.globals[b + 1], self.globals[b + 2]],
            None => problem.boresight_fixed,
        }
    }

    /// R_P^L = R_B^L · ΔR_P^B (seed paper, equation 2).
    pub fn camera_rotation(&self, problem: &Problem, e: usize) -> Matrix3<f64> {
        rotation(self.body[e]) * rotation(self.boresight(problem))
    }

    fn self_calibration_values<'s>(&'s self, problem: &Problem) -> &'s [f64] {
        let s = problem.self_calibration_start;
        &self.globals[s..s + problem.self_calibration.len()]
    }
}

/// Per exposure, what every observation of the image shares: R_P^L and its partials
/// ∂R/∂(ω_B, φ_B, κ_B) = ∂R_B·ΔR and ∂R/∂(Δω, Δφ, Δκ) = R_B·∂ΔR.
#[derive(Debug, Clone)]
pub struct Frame {
    pub rotation: Matrix3<f64>,
    pub d_body: [Matrix3<f64>; 3],
    pub d_boresight: [Matrix3<f64>; 3],
}

/// The [`Frame`] of every exposure at `state`.
pub fn frames(problem: &Problem, state: &State) -> Vec<Frame> {
    let boresight = state.boresight(problem);
    let r_bore = rotation(boresight);
    let bore_partials = rotation_partials(boresight);
    state
        .body
        .iter()
        .map(|body| {
            let r_body = rotation(*body);
            let p = rotation_partials(*body);
            Frame {
                rotation: r_body * r_bore,
                d_body: [p[0] * r_bore, p[1] * r_bore, p[2] * r_bore],
                d_boresight: [
                    r_body * bore_partials[0],
                    r_body * bore_partials[1],
                    r_body * bore_partials[2],
                ],
            }
        })
        .collect()
}

/// The self-calibration basis of observation `i` (reduced coordinates x̄, ȳ): the problem's
/// cached one, or evaluated into `local`.
fn observation_basis<'b>(
    problem: &'b Problem,
    i: usize,
    xbar: f64,
    ybar: f64,
    local: &'b mut Option<[(f64, f64); MAX_IMAGE_GLOBALS]>,
) -> &'b [(f64, f64)] {
    if let Some(basis) = problem.observation_basis(i) {
        return basis;
    }
    let k = problem.self_calibration.len();
    let local = local.insert([(0.0, 0.0); MAX_IMAGE_GLOBALS]);
    problem.self_calibration.basis(xbar, ybar, &mut local[..k]);
    &local[..k]
}

/// (Δx, Δy) = Σ pₖ fₖ, summed in the order of `SelfCalibrationModel::correction`.
fn correction(basis: &[(f64, f64)], values: &[f64]) -> (f64, f64) {
    let (mut dx, mut dy) = (0.0, 0.0);
    for ((fx, fy), value) in basis.iter().zip(values) {
        dx += value * fx;
        dy += value * fy;
    }
    (dx, dy)
}

/// Linearises image observation `i` at `state` (`frames` from [`frames`] at the same state).
#[inline]
pub fn image_row(problem: &Problem, state: &State, frames: &[Frame], i: usize) -> ImageRow {
    let flight = problem.flight;
    let obs = &flight.observations[i];
    let cam = &flight.camera;
    let (e, j) = (obs.exposure, obs.point);
    let scale = problem.image_weight_roots[i]
        / (obs.sigma_mm * problem.variance_factors[GROUP_IMAGE].sqrt());

    let frame = &frames[e];
    let r = frame.rotation;
    let d = state.points[j] - state.centres[e];
    let uvw = r.tr_mul(&d);
    let c = cam.focal_length_mm;
    let pp = cam.principal_point_mm;
    let xbar = obs.xy_mm[0] - pp[0];
    let ybar = obs.xy_mm[1] - pp[1];
    // The self-calibration basis once, for both the correction and the Jacobian columns.
    let mut local = None;
    let basis = observation_basis(problem, i, xbar, ybar, &mut local);
    let (dx, dy) = correction(basis, state.self_calibration_values(problem));
    let model = Vector2::new(
        pp[0] - c * uvw.x / uvw.z + dx,
        pp[1] - c * uvw.y / uvw.z + dy,
    );
    let residual = (model - Vector2::new(obs.xy_mm[0], obs.xy_mm[1])) * scale;

    let dxy = d_xy_d_uvw(&uvw, c) * scale; // 2×3
    let rt = r.transpose();
    let j_point = dxy * rt; // d(xy)/d(point): 2×3
    let mut j_exposure = Matrix2x6::zeros();
    j_exposure
        .fixed_view_mut::<2, 3>(0, 0)
        .copy_from(&(-j_point));
    for a in 0..3 {
        let duvw = frame.d_body[a].tr_mul(&d);
        j_exposure
            .fixed_view_mut::<2, 1>(0, 3 + a)
            .copy_from(&(dxy * duvw));
    }
    let mut j_globals = [(0usize, Vector2::zeros()); MAX_IMAGE_GLOBALS];
    let mut n = 0;
    if let Some(b) = problem.boresight {
        for a in 0..3 {
            let duvw = frame.d_boresight[a].tr_mul(&d);
            j_globals[n] = (b + a, dxy * duvw);
            n += 1;
        }
    }
    if !basis.is_empty() {
        for (t, (fx, fy)) in basis.iter().enumerate() {
            j_globals[n] = (
                problem.self_calibration_start + t,
                Vector2::new(*fx, *fy) * scale,
            );
            n += 1;
        }
    }
    ImageRow {
        r: residual,
        j_exposure,
        j_point,
        j_globals,
        n_globals: n,
    }
}

/// How many rows [`prior_rows`] yields (for the redundancy, without linearising them).
pub fn prior_count(problem: &Problem) -> usize {
    let flight = problem.flight;
    let mut n = 0;
    if problem.uses_gnss_ins() {
        for exp in &flight.exposures {
            n += usize::from(exp.position.is_some()) + usize::from(exp.attitude_rad.is_some());
        }
    }
    n + flight
        .points
        .iter()
        .enumerate()
        .filter(|(j, p)| {
            p.is_control() && problem.point_active(*j) && p.xyz.is_some() && p.sigma_m.is_some()
        })
        .count()
}

/// All GNSS, INS and control observations, linearised.
pub fn prior_rows(problem: &Problem, state: &State) -> Vec<PriorRow> {
    let flight = problem.flight;
    let mut rows = Vec::new();
    if problem.uses_gnss_ins() {
        for (e, exp) in flight.exposures.iter().enumerate() {
            let links = problem.links[e];
            if let Some(observed) = exp.position {
                let observed = Vector3::from(observed) - problem.origin;
                let vf = problem.variance_factors[GROUP_GNSS].sqrt();
                let weight = whitening(
                    problem.prior_whitening.position[e].as_ref(),
                    exp.sigma_position_m,
                    vf,
                );
                let mut model = state.centres[e];
                let mut j_exposure = Matrix3x6::zeros();
                j_exposure.fixed_view_mut::<3, 3>(0, 0).copy_from(&weight);
                let mut j_globals = Vec::new();
                if let Some(start) = links.position_offset {
                    model += Vector3::new(
                        state.globals[start],
                        state.globals[start + 1],
                        state.globals[start + 2],
                    );
                    for a in 0..3 {
                        j_globals.push((start + a, weight.column(a).into_owned()));
                    }
                }
                if let Some((start, dt)) = links.position_drift {
                    model += Vector3::new(
                        state.globals[start],
                        state.globals[start + 1],
                        state.globals[start + 2],
                    ) * dt;
                    for a in 0..3 {
                        j_globals.push((start + a, weight.column(a) * dt));
                    }
                }
                if let Some(start) = problem.lever_arm {
                    // X̃0 = X0 + R_B^L · l: the lever arm rotates with the attitude.
                    let lever = Vector3::new(
                        state.globals[start],
                        state.globals[start + 1],
                        state.globals[start + 2],
                    );
                    let r_body = rotation(state.body[e]);
                    model += r_body * lever;
                    let partials = rotation_partials(state.body[e]);
                    for a in 0..3 {
                        j_exposure
                            .fixed_view_mut::<3, 1>(0, 3 + a)
                            .copy_from(&(weight * partials[a] * lever));
                        j_globals.push((start + a, weight * r_body.column(a)));
                    }
                }
                rows.push(PriorRow {
                    group: GROUP_GNSS,
                    exposure: Some(e),
                    point: None,
                    r: weight * (model - observed),
                    j_exposure,
                    j_point: Matrix3::zeros(),
                    j_globals,
                });
            }
            if let Some(observed) = exp.attitude_rad {
                let vf = problem.variance_factors[GROUP_INS].sqrt();
                let weight = whitening(
                    problem.prior_whitening.attitude[e].as_ref(),
                    exp.sigma_attitude_rad,
                    vf,
                );
                let mut model = state.body[e];
                let mut j_exposure = Matrix3x6::zeros();
                j_exposure.fixed_view_mut::<3, 3>(0, 3).copy_from(&weight);
                let mut j_globals = Vec::new();
                let s = links.strip;
                for axis in 0..3 {
                    let Some(start) = problem.strip_offsets[axis] else {
                        continue;
                    };
                    let free = problem.free_strips();
                    if s < free {
                        model[axis] += state.globals[start + s];
                        j_globals.push((start + s, weight.column(axis).into_owned()));
                    } else {
                        for k in 0..free {
                            model[axis] -= state.globals[start + k];
                            j_globals.push((start + k, -weight.column(axis)));
                        }
                    }
                }
                if let Some((start, dt)) = links.attitude_drift {
                    for a in 0..3 {
                        model[a] += state.globals[start + a] * dt;
                        j_globals.push((start + a, weight.column(a) * dt));
                    }
                }
                let diff = Vector3::new(
                    angle_difference(model[0], observed[0]),
                    angle_difference(model[1], observed[1]),
                    angle_difference(model[2], observed[2]),
                );
                rows.push(PriorRow {
                    group: GROUP_INS,
                    exposure: Some(e),
                    point: None,
                    r: weight * diff,
                    j_exposure,
                    j_point: Matrix3::zeros(),
                    j_globals,
                });
            }
        }
    }
    for (j, p) in flight.points.iter().enumerate() {
        if !p.is_control() || !problem.point_active(j) {
            continue;
        }
        let (Some(xyz), Some(sigma)) = (p.xyz, p.sigma_m) else {
            continue;
        };
        let vf = problem.variance_factors[GROUP_CONTROL].sqrt();
        let weight = whitening(problem.prior_whitening.point[j].as_ref(), sigma, vf);
        rows.push(PriorRow {
            group: GROUP_CONTROL,
            exposure: None,
            point: Some(j),
            r: weight * (state.points[j] - (Vector3::from(xyz) - problem.origin)),
            j_exposure: Matrix3x6::zeros(),
            j_point: weight,
            j_globals: Vec::new(),
        });
    }
    rows
}

/// The whitening W of a 3-vector observation, Wᵀ W = (vf² · Σ)⁻¹ with `vf` the square root of
/// the group's variance factor: diag(1/(σ·vf)) where the sigmas are independent, else L⁻¹/vf
/// with Σ = L Lᵀ, `inverse_l` = L⁻¹ from [`Problem::prior_whitening`] (a geodetic frame rotates
/// the document's sigmas into L, which couples the axes).
fn whitening(inverse_l: Option<&Matrix3<f64>>, sigma: [f64; 3], vf: f64) -> Matrix3<f64> {
    match inverse_l {
        Some(w) => w / vf,
        None => Matrix3::from_diagonal(&Vector3::from(sigma).map(|s| 1.0 / (s * vf))),
    }
}

/// The whitened residual of image observation `i` alone (no Jacobian): the cost's hot path.
pub fn image_residual(
    problem: &Problem,
    state: &State,
    i: usize,
    r_cam: &[Matrix3<f64>],
) -> Vector2<f64> {
    let flight = problem.flight;
    let obs = &flight.observations[i];
    let cam = &flight.camera;
    let uvw =
        r_cam[obs.exposure].transpose() * (state.points[obs.point] - state.centres[obs.exposure]);
    let c = cam.focal_length_mm;
    let pp = cam.principal_point_mm;
    let mut local = None;
    let basis = observation_basis(
        problem,
        i,
        obs.xy_mm[0] - pp[0],
        obs.xy_mm[1] - pp[1],
        &mut local,
    );
    let (dx, dy) = correction(basis, state.self_calibration_values(problem));
    let model = Vector2::new(
        pp[0] - c * uvw.x / uvw.z + dx,
        pp[1] - c * uvw.y / uvw.z + dy,
    );
    (model - Vector2::new(obs.xy_mm[0], obs.xy_mm[1])) * problem.image_weight_roots[i]
        / (obs.sigma_mm * problem.variance_factors[GROUP_IMAGE].sqrt())
}

/// vᵀPv at `state`: the sum of squared whitened residuals.
pub fn cost(problem: &Problem, state: &State) -> f64 {
    let r_cam: Vec<Matrix3<f64>> = (0..state.centres.len())
        .map(|e| state.camera_rotation(problem, e))
        .collect();
    let mut sum = 0.0;
    for i in 0..problem.flight.observations.len() {
        if !problem.removed[i] {
            sum += image_residual(problem, state, i, &r_cam).norm_squared();
        }
    }
    sum + prior_rows(problem, state)
        .iter()
        .map(|r| r.r.norm_squared())
        .sum::<f64>()
}
