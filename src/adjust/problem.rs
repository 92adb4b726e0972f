//! The unknowns of one adjustment and their layout (seed paper, equations 2–4): per exposure
//! the perspective centre and the body attitude; per object point its coordinates; and the
//! global calibration parameters — boresight, lever arm, position offsets and drifts, attitude
//! drifts, zero-sum strip attitude offsets, self-calibration.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::self_calibration::SelfCalibrationModel;
use crate::flight::{AttitudeOffsetMode, BoresightMode, Flight, GroupMode, LeverArmMode};

/// What a global parameter is. Axis 0, 1, 2 = X, Y, Z or ω, φ, κ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlobalKind {
    Boresight {
        axis: usize,
    },
    LeverArm {
        axis: usize,
    },
    PositionOffset {
        group: usize,
        axis: usize,
    },
    PositionDrift {
        group: usize,
        axis: usize,
    },
    AttitudeDrift {
        group: usize,
        axis: usize,
    },
    /// Free strip offset; the last strip's is minus the sum of the others (zero sum).
    StripAttitudeOffset {
        strip: usize,
        axis: usize,
    },
    SelfCalibration {
        term: usize,
    },
}

impl GlobalKind {
    /// Offsets, drifts and self-calibration are tested for significance (conventions.md).
    pub fn is_testable(self) -> bool {
        !matches!(
            self,
            Self::Boresight { .. } | Self::StripAttitudeOffset { .. } | Self::LeverArm { .. }
        )
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct GlobalParam {
    pub kind: GlobalKind,
    pub name: String,
}

/// A block or strip group of exposures with its mean time t̄ (conventions.md).
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    pub name: String,
    pub t_mean: f64,
}

/// Where one exposure's GNSS/INS observations find their group parameters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExposureLinks {
    /// First of three global indices (a0, b0, c0).
    pub position_offset: Option<usize>,
    /// First of three global indices (a1, b1, c1) and t − t̄.
    pub position_drift: Option<(usize, f64)>,
    /// First of three global indices (u1, v1, w1) and t − t̄.
    pub attitude_drift: Option<(usize, f64)>,
    pub strip: usize,
}

/// Which observation groups enter: the full integrated adjustment, or control only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Integrated,
    /// Classical aerial triangulation: no GNSS/INS observations, no calibration unknowns
    /// but self-calibration (the reference of the EO differences, tables 2–3).
    ControlOnly,
}

/// The layout of the unknowns of one adjustment of one flight.
#[derive(Debug, Clone)]
pub struct Problem<'a> {
    pub flight: &'a Flight,
    pub mode: Mode,
    /// Object coordinates are reduced by this origin internally (SXB lies at X ≈ 1e6 m).
    pub origin: Vector3<f64>,
    pub globals: Vec<GlobalParam>,
    /// Global parameters held at their value (eliminated as insignificant).
    pub held: Vec<bool>,
    pub boresight: Option<usize>,
    /// Fixed boresight (radians) where it is not estimated.
    pub boresight_fixed: [f64; 3],
    pub lever_arm: Option<usize>,
    pub self_calibration: SelfCalibrationModel,
    pub self_calibration_start: usize,
    pub position_groups: Vec<Group>,
    pub position_drift_groups: Vec<Group>,
    pub attitude_drift_groups: Vec<Group>,
    pub strips: Vec<String>,
    /// Axes with strip offsets, and the global index of strip 0 of each such axis.
    pub strip_offsets: [Option<usize>; 3],
    pub links: Vec<ExposureLinks>,
    /// Observations left out (removed by data snooping).
    pub removed: Vec<bool>,
    /// Points that have image observations, and for each point its observation indices.
    pub point_observations: Vec<Vec<usize>>,
    /// Variance factors (σ² scale) per group: image, GNSS, INS, control.
    pub variance_factors: PerGroup<f64>,
    /// √wᵢ of each image observation's robust weight factor wᵢ (1 without `robust`; see
    /// `robust.rs`): its weight is wᵢ/σᵢ². The root is what every linearisation multiplies by.
    pub image_weight_roots: Vec<f64>,
    /// The self-calibration basis of every image observation (row-major, one run of
    /// `self_calibration.len()` per observation): it depends on the measured coordinates only,
    /// so it is evaluated once instead of in every linearisation. Empty where it would exceed
    /// [`BASIS_CACHE_MAX`] entries (then computed on the fly).
    pub self_calibration_basis: Vec<(f64, f64)>,
    /// L⁻¹ of each full a priori covariance Σ = L Lᵀ (exposure positions, attitudes, control
    /// points; `None` where the sigmas are independent): a geodetic frame couples the axes, and
    /// the Cholesky factor and its inverse would otherwise be redone in every linearisation.
    pub prior_whitening: PriorWhitening,
}

/// See [`Problem::prior_whitening`].
#[derive(Debug, Clone, Default)]
pub struct PriorWhitening {
    pub position: Vec<Option<Matrix3<f64>>>,
    pub attitude: Vec<Option<Matrix3<f64>>>,
    pub point: Vec<Option<Matrix3<f64>>>,
}

impl PriorWhitening {
    fn of(flight: &Flight) -> Self {
        Self {
            position: flight
                .exposures
                .iter()
                .map(|e| inverse_cholesky(e.position_covariance.as_ref()))
                .collect(),
            attitude: flight
                .exposures
                .iter()
                .map(|e| inverse_cholesky(e.attitude_covariance.as_ref()))
                .collect(),
            point: flight
                .points
                .iter()
                .map(|p| inverse_cholesky(p.covariance_m2.as_ref()))
                .collect(),
        }
    }
}

/// L⁻¹ with Σ = L Lᵀ; `None` without a covariance or where Σ is not positive definite (then
/// the sigmas alone weight the observation, as before).
fn inverse_cholesky(covariance: Option<&[[f64; 3]; 3]>) -> Option<Matrix3<f64>> {
    let c = covariance?;
    Matrix3::from_fn(|r, k| c[r][k])
        .cholesky()?
        .l()
        .try_inverse()
}

/// Largest cached self-calibration basis (entries of 16 bytes: 16 MB).
pub const BASIS_CACHE_MAX: usize = 1 << 20;

/// The observation groups of the integrated adjustment (seed paper, equation 4), each with its
/// own variance component and outlier tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ObservationGroup {
    Image,
    GnssPosition,
    InsAttitude,
    Control,
}

impl ObservationGroup {
    /// Every group, in the order of [`ObservationGroup::index`].
    pub const ALL: [Self; 4] = [
        Self::Image,
        Self::GnssPosition,
        Self::InsAttitude,
        Self::Control,
    ];

    /// Position in per-group arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The group's name in results (api-v1.md: `flagged_observations[].group`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Image => "image",
            Self::GnssPosition => "gnss_position",
            Self::InsAttitude => "ins_attitude",
            Self::Control => "control",
        }
    }

    /// Component names of the group's rows (`x`, `y` for image; a 3-vector otherwise).
    pub fn components(self) -> &'static [&'static str] {
        match self {
            Self::Image => &["x", "y"],
            Self::GnssPosition | Self::Control => &["x", "y", "z"],
            Self::InsAttitude => &["omega", "phi", "kappa"],
        }
    }
}

/// One value per observation group (variance factors, sums), indexed by the group.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerGroup<T>(pub [T; 4]);

impl<T> std::ops::Index<ObservationGroup> for PerGroup<T> {
    type Output = T;

    fn index(&self, g: ObservationGroup) -> &T {
        &self.0[g.index()]
    }
}

impl<T> std::ops::IndexMut<ObservationGroup> for PerGroup<T> {
    fn index_mut(&mut self, g: ObservationGroup) -> &mut T {
        &mut self.0[g.index()]
    }
}

pub const GROUP_IMAGE: ObservationGroup = ObservationGroup::Image;
pub const GROUP_GNSS: ObservationGroup = ObservationGroup::GnssPosition;
pub const GROUP_INS: ObservationGroup = ObservationGroup::InsAttitude;
pub const GROUP_CONTROL: ObservationGroup = ObservationGroup::Control;

impl<'a> Problem<'a> {
    /// Lays out the unknowns the flight's options ask for.
    pub fn new(flight: &'a Flight, mode: Mode) -> Self {
        let opts = &flight.options;
        let integrated = mode == Mode::Integrated;
        let origin = reduction_origin(flight);
        let strips = flight.strips();
        let mut globals = Vec::new();
        let push = |globals: &mut Vec<GlobalParam>, kind, name: String| {
            globals.push(GlobalParam { kind, name });
            globals.len() - 1
        };
        let mut boresight = None;
        let any_attitude = flight.exposures.iter().any(|e| e.attitude_rad.is_some());
        let any_position = flight.exposures.iter().any(|e| e.position.is_some());
        if integrated && opts.boresight == BoresightMode::Estimate && any_attitude {
            let start = globals.len();
            for (axis, n) in ["omega", "phi", "kappa"].iter().enumerate() {
                push(
                    &mut globals,
                    GlobalKind::Boresight { axis },
                    format!("boresight.{n}"),
                );
            }
            boresight = Some(start);
        }
        let mut lever_arm = None;
        if integrated && opts.lever_arm == LeverArmMode::Estimate && any_position {
            let start = globals.len();
            for (axis, n) in ["x", "y", "z"].iter().enumerate() {
                push(
                    &mut globals,
                    GlobalKind::LeverArm { axis },
                    format!("lever_arm.{n}"),
                );
            }
            lever_arm = Some(start);
        }
        let mut links = vec![ExposureLinks::default(); flight.exposures.len()];
        for (e, exp) in flight.exposures.iter().enumerate() {
            links[e].strip = strips.iter().position(|s| *s == exp.strip).unwrap_or(0);
        }
        let groups_for = |mode: GroupMode,
                          needs: &dyn Fn(usize) -> bool|
         -> Vec<(String, Vec<usize>)> {
            let members: Vec<usize> = (0..flight.exposures.len()).filter(|e| needs(*e)).collect();
            match mode {
                GroupMode::None => Vec::new(),
                GroupMode::Block if members.is_empty() => Vec::new(),
                GroupMode::Block => vec![("block".to_string(), members)],
                GroupMode::Strip => strips
                    .iter()
                    .map(|s| {
                        (
                            s.clone(),
                            members
                                .iter()
                                .copied()
                                .filter(|e| flight.exposures[*e].strip == *s)
                                .collect::<Vec<_>>(),
                        )
                    })
                    .filter(|(_, m)| !m.is_empty())
                    .collect(),
            }
        };
        let has_pos = |e: usize| flight.exposures[e].position.is_some();
        let has_att = |e: usize| flight.exposures[e].attitude_rad.is_some();
        let mean_time = |m: &[usize]| {
            m.iter().map(|e| flight.exposures[*e].time_s).sum::<f64>() / m.len() as f64
        };

        let mut position_groups = Vec::new();
        let mut position_drift_groups = Vec::new();
        let mut attitude_drift_groups = Vec::new();
        if integrated {
            for (gi, (name, members)) in groups_for(opts.position_offsets, &has_pos)
                .into_iter()
                .enumerate()
            {
                let start = globals.len();
                for (axis, p) in ["a0", "b0", "c0"].iter().enumerate() {
                    push(
                        &mut globals,
                        GlobalKind::PositionOffset { group: gi, axis },
                        format!("{name}.{p}"),
                    );
                }
                for e in &members {
                    links[*e].position_offset = Some(start);
                }
                position_groups.push(Group {
                    t_mean: mean_time(&members),
                    name,
                });
            }
            for (gi, (name, members)) in groups_for(opts.position_drift, &has_pos)
                .into_iter()
                .enumerate()
            {
                let start = globals.len();
                for (axis, p) in ["a1", "b1", "c1"].iter().enumerate() {
                    push(
                        &mut globals,
                        GlobalKind::PositionDrift { group: gi, axis },
                        format!("{name}.{p}"),
                    );
                }
                let t_mean = mean_time(&members);
                for e in &members {
                    links[*e].position_drift = Some((start, flight.exposures[*e].time_s - t_mean));
                }
                position_drift_groups.push(Group { t_mean, name });
            }
            for (gi, (name, members)) in groups_for(opts.attitude_drift, &has_att)
                .into_iter()
                .enumerate()
            {
                let start = globals.len();
                for (axis, p) in ["u1", "v1", "w1"].iter().enumerate() {
                    push(
                        &mut globals,
                        GlobalKind::AttitudeDrift { group: gi, axis },
                        format!("{name}.{p}"),
                    );
                }
                let t_mean = mean_time(&members);
                for e in &members {
                    links[*e].attitude_drift = Some((start, flight.exposures[*e].time_s - t_mean));
                }
                attitude_drift_groups.push(Group { t_mean, name });
            }
        }
        let mut strip_offsets = [None; 3];
        if integrated && any_attitude && strips.len() > 1 {
            let axes: &[usize] = match opts.attitude_offsets {
                AttitudeOffsetMode::None => &[],
                AttitudeOffsetMode::Strip => &[2],
                AttitudeOffsetMode::StripAll => &[0, 1, 2],
            };
            for &axis in axes {
                strip_offsets[axis] = Some(globals.len());
                let p = ["u0", "v0", "w0"][axis];
                for (s, name) in strips.iter().enumerate().take(strips.len() - 1) {
                    push(
                        &mut globals,
                        GlobalKind::StripAttitudeOffset { strip: s, axis },
                        format!("{name}.{p}"),
                    );
                }
            }
        }
        let self_calibration = SelfCalibrationModel::new(
            &opts.self_calibration,
            flight.camera.focal_length_mm,
            flight.camera.ebner_b_mm,
        );
        let k = self_calibration.len();
        let self_calibration_basis = if k > 0 && flight.observations.len() * k <= BASIS_CACHE_MAX {
            let pp = flight.camera.principal_point_mm;
            let mut basis = vec![(0.0, 0.0); flight.observations.len() * k];
            for (o, out) in flight.observations.iter().zip(basis.chunks_exact_mut(k)) {
                self_calibration.basis(o.xy_mm[0] - pp[0], o.xy_mm[1] - pp[1], out);
            }
            basis
        } else {
            Vec::new()
        };
        let self_calibration_start = globals.len();
        for (k, term) in self_calibration.terms.iter().enumerate() {
            push(
                &mut globals,
                GlobalKind::SelfCalibration { term: k },
                term.label(),
            );
        }
        let mut point_observations = vec![Vec::new(); flight.points.len()];
        for (i, o) in flight.observations.iter().enumerate() {
            point_observations[o.point].push(i);
        }
        let mut held = vec![false; globals.len()];
        // R_B^L·(0, 0, l_z) ≈ (0, 0, l_z) for any heading of a level camera: with a vertical
        // position offset the vertical lever arm is not separable, so it is held at zero.
        if let Some(l) = lever_arm {
            if !position_groups.is_empty() {
                held[l + 2] = true;
            }
        }
        Self {
            flight,
            mode,
            origin,
            held,
            globals,
            boresight,
            boresight_fixed: opts.boresight_value_rad,
            lever_arm,
            self_calibration,
            self_calibration_start,
            position_groups,
            position_drift_groups,
            attitude_drift_groups,
            strips,
            strip_offsets,
            links,
            removed: vec![false; flight.observations.len()],
            point_observations,
            variance_factors: PerGroup([1.0; 4]),
            image_weight_roots: vec![1.0; flight.observations.len()],
            self_calibration_basis,
            prior_whitening: PriorWhitening::of(flight),
        }
    }

    pub fn uses_gnss_ins(&self) -> bool {
        self.mode == Mode::Integrated
    }

    /// Number of strips carrying free offsets per axis (the last strip is dependent).
    pub fn free_strips(&self) -> usize {
        self.strips.len().saturating_sub(1)
    }

    /// Column of each global parameter in the reduced system's global block (`None`: held).
    pub fn active_columns(&self) -> (Vec<Option<usize>>, usize) {
        let mut next = 0;
        let cols = self
            .held
            .iter()
            .map(|h| {
                if *h {
                    None
                } else {
                    next += 1;
                    Some(next - 1)
                }
            })
            .collect();
        (cols, next)
    }

    /// The cached self-calibration basis of image observation `i`, if cached.
    pub fn observation_basis(&self, i: usize) -> Option<&[(f64, f64)]> {
        let k = self.self_calibration.len();
        self.self_calibration_basis.get(i * k..(i + 1) * k)
    }

    /// Is the block large enough for its per-point work to go to rayon's pool? A calibration
    /// flight (a few hundred points) is not: handing it over would cost more than it saves,
    /// and the service's workers each adjust their own flight on their own thread.
    pub fn parallel(&self) -> bool {
        self.flight.points.len() >= PARALLEL_POINTS
    }

    /// `f` of every point in point order: on rayon's pool where [`Self::parallel`].
    pub fn map_points<T, F>(&self, f: F) -> Vec<T>
    where
        T: Send,
        F: Fn(usize) -> T + Sync + Send,
    {
        let n = self.flight.points.len();
        if self.parallel() {
            (0..n).into_par_iter().map(f).collect()
        } else {
            (0..n).map(f).collect()
        }
    }

    /// Does point `j` take part (has at least one kept image observation)?
    pub fn point_active(&self, j: usize) -> bool {
        self.point_observations[j].iter().any(|i| !self.removed[*i])
    }
}

/// Points from which a block's per-point work runs in parallel (see [`Problem::parallel`]).
pub const PARALLEL_POINTS: usize = 4096;

/// A round origin near the data, so that products of coordinates stay well conditioned.
fn reduction_origin(flight: &Flight) -> Vector3<f64> {
    let mut sum = Vector3::zeros();
    let mut n = 0.0;
    for p in &flight.points {
        if let Some(x) = p.xyz {
            sum += Vector3::from(x);
            n += 1.0;
        }
    }
    for e in &flight.exposures {
        if let Some(x) = e.position {
            sum += Vector3::from(x);
            n += 1.0;
        }
    }
    if n == 0.0 {
        return Vector3::zeros();
    }
    (sum / n).map(|v| (v / 1000.0).round() * 1000.0)
}
