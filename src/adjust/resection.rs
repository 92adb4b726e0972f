//! Initial values: GNSS/INS where observed, otherwise space resection from control points
//! (a nadir similarity, refined by Gauss–Newton), alternating with forward intersection of
//! tie points until every exposure is oriented.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use super::AdjustError;
use super::collinearity::d_xy_d_uvw;
use super::evaluate::State;
use super::forward_intersection::{Ray, intersect};
use super::problem::Problem;
use super::rotation::{angles, rotation, rotation_partials};

/// Camera pose: centre (reduced) and camera rotation R_P^L.
#[derive(Debug, Clone, Copy)]
struct Pose {
    centre: Vector3<f64>,
    rotation: Matrix3<f64>,
}

/// Builds the initial state for `problem`.
pub fn initial_state(problem: &Problem) -> Result<State, AdjustError> {
    let flight = problem.flight;
    let n_exp = flight.exposures.len();
    let cam = &flight.camera;
    let c = cam.focal_length_mm;
    let pp = cam.principal_point_mm;
    let boresight = match problem.boresight {
        Some(_) => flight.options.boresight_value_rad,
        None => problem.boresight_fixed,
    };
    let r_bore = rotation(boresight);
    let mut poses: Vec<Option<Pose>> = vec![None; n_exp];
    for (e, exp) in flight.exposures.iter().enumerate() {
        if let (Some(p), Some(a)) = (exp.position, exp.attitude_rad) {
            poses[e] = Some(Pose {
                centre: Vector3::from(p) - problem.origin,
                rotation: rotation(a) * r_bore,
            });
        }
    }
    let mut known: Vec<Option<Vector3<f64>>> = flight
        .points
        .iter()
        .map(|p| {
            if p.is_control() {
                p.xyz.map(|x| Vector3::from(x) - problem.origin)
            } else {
                None
            }
        })
        .collect();
    let obs_of_exposure = {
        let mut v = vec![Vec::new(); n_exp];
        for (i, o) in flight.observations.iter().enumerate() {
            if !problem.removed[i] {
                v[o.exposure].push(i);
            }
        }
        v
    };
    let ray = |pose: &Pose, xy: [f64; 2]| Ray {
        centre: pose.centre,
        rotation: pose.rotation,
        xy_mm: xy,
        focal_length_mm: c,
        principal_point_mm: pp,
    };
    // The kept rays of a point's observations from the exposures oriented so far.
    let rays_of = |poses: &[Option<Pose>], list: &[usize]| -> Vec<Ray> {
        list.iter()
            .filter(|i| !problem.removed[**i])
            .filter_map(|i| {
                let o = &flight.observations[*i];
                poses[o.exposure].as_ref().map(|p| ray(p, o.xy_mm))
            })
            .collect()
    };
    for _round in 0..n_exp + 1 {
        // Every exposure oriented (by GNSS/INS, as a rule): the points are intersected once,
        // from all their rays, in parallel below.
        if poses.iter().all(Option::is_some) {
            break;
        }
        // Intersect every unknown point seen by two oriented exposures.
        for (j, list) in problem.point_observations.iter().enumerate() {
            if known[j].is_some() {
                continue;
            }
            known[j] = intersect(&rays_of(&poses, list));
        }
        let mut progress = false;
        for e in 0..n_exp {
            if poses[e].is_some() {
                continue;
            }
            let pairs: Vec<([f64; 2], Vector3<f64>)> = obs_of_exposure[e]
                .iter()
                .filter_map(|i| {
                    let o = &flight.observations[*i];
                    known[o.point].map(|x| (o.xy_mm, x))
                })
                .collect();
            if pairs.len() < 3 {
                continue;
            }
            let exp = &flight.exposures[e];
            let guess = similarity_guess(&pairs, c, pp);
            let guess = match exp.position {
                Some(p) => Pose {
                    centre: Vector3::from(p) - problem.origin,
                    ..guess
                },
                None => guess,
            };
            if let Some(pose) = refine(guess, &pairs, c, pp) {
                poses[e] = Some(pose);
                progress = true;
            }
        }
        if poses.iter().all(Option::is_some) || !progress {
            break;
        }
    }
    if let Some(e) = poses.iter().position(Option::is_none) {
        let id = &flight.exposures[e].id;
        return Err(AdjustError::undetermined(
            Some(&format!("/exposures/{e}")),
            vec![format!("exposure {id}")],
            format!(
                "exposure {id} has no GNSS/INS orientation and too few control or tie points with known coordinates (at least 3) for a space resection"
            ),
        ));
    }
    // With every exposure oriented, intersect all non-control points from all their rays.
    // Each point on its own: in parallel, in point order.
    let intersected: Vec<Option<Vector3<f64>>> = problem.map_points(|j| {
        (!flight.points[j].is_control())
            .then(|| intersect(&rays_of(&poses, &problem.point_observations[j])))
            .flatten()
    });
    for (k, x) in known.iter_mut().zip(intersected) {
        if x.is_some() {
            *k = x;
        }
    }
    // Points no oriented pair could intersect are left at the block centre; the determinability
    // check refuses those with fewer than two rays.
    let centroid = poses
        .iter()
        .flatten()
        .map(|p| p.centre)
        .sum::<Vector3<f64>>()
        / n_exp as f64;
    let points = known
        .iter()
        .enumerate()
        .map(|(j, k)| {
            let p = &flight.points[j];
            if p.is_control() {
                p.xyz
                    .map(|x| Vector3::from(x) - problem.origin)
                    .unwrap_or(centroid)
            } else {
                k.unwrap_or(centroid)
            }
        })
        .collect();
    let mut globals = vec![0.0; problem.globals.len()];
    if let Some(b) = problem.boresight {
        globals[b..b + 3].copy_from_slice(&boresight);
    }
    let poses: Vec<Pose> = poses.into_iter().flatten().collect();
    Ok(State {
        centres: poses.iter().map(|p| p.centre).collect(),
        body: poses
            .iter()
            .map(|p| angles(&(p.rotation * r_bore.transpose())))
            .collect(),
        points,
        globals,
    })
}

/// Nadir similarity: (X, Y) = (X0, Y0) + (H/c)·Rz(κ)·(x̄, ȳ), Z0 = mean Z + H.
fn similarity_guess(pairs: &[([f64; 2], Vector3<f64>)], c: f64, pp: [f64; 2]) -> Pose {
    // Unknowns (a, b, tx, ty): X = a x − b y + tx, Y = b x + a y + ty.
    let mut n = nalgebra::Matrix4::zeros();
    let mut g = nalgebra::Vector4::zeros();
    for (xy, p) in pairs {
        let (x, y) = (xy[0] - pp[0], xy[1] - pp[1]);
        for (row, rhs) in [
            (nalgebra::Vector4::new(x, -y, 1.0, 0.0), p.x),
            (nalgebra::Vector4::new(y, x, 0.0, 1.0), p.y),
        ] {
            n += row * row.transpose();
            g += row * rhs;
        }
    }
    let s = n.try_inverse().map(|ni| ni * g).unwrap_or_default();
    let (a, b) = (s[0], s[1]);
    let kappa = b.atan2(a);
    let h = c * (a * a + b * b).sqrt();
    let mean_z = pairs.iter().map(|(_, p)| p.z).sum::<f64>() / pairs.len() as f64;
    Pose {
        centre: Vector3::new(s[2], s[3], mean_z + h),
        rotation: rotation([0.0, 0.0, kappa]),
    }
}

/// Six-parameter resection by Gauss–Newton on the image residuals.
fn refine(
    mut pose: Pose,
    pairs: &[([f64; 2], Vector3<f64>)],
    c: f64,
    pp: [f64; 2],
) -> Option<Pose> {
    let mut ang = angles(&pose.rotation);
    for _ in 0..30 {
        let r = rotation(ang);
        let partials = rotation_partials(ang);
        let mut n = Matrix6::zeros();
        let mut g = Vector6::zeros();
        for (xy, p) in pairs {
            let d = p - pose.centre;
            let uvw = r.transpose() * d;
            if uvw.z >= 0.0 {
                return None;
            }
            let res = nalgebra::Vector2::new(
                pp[0] - c * uvw.x / uvw.z - xy[0],
                pp[1] - c * uvw.y / uvw.z - xy[1],
            );
            let dxy = d_xy_d_uvw(&uvw, c);
            let mut j = nalgebra::Matrix2x6::zeros();
            j.fixed_view_mut::<2, 3>(0, 0)
                .copy_from(&(-dxy * r.transpose()));
            for a in 0..3 {
                j.fixed_view_mut::<2, 1>(0, 3 + a)
                    .copy_from(&(dxy * (partials[a].transpose() * d)));
            }
            n += j.transpose() * j;
            g += j.transpose() * res;
        }
        let step = n.try_inverse()? * g;
        pose.centre -= step.fixed_rows::<3>(0);
        for a in 0..3 {
            ang[a] -= step[3 + a];
        }
        if step.norm() < 1e-10 {
            break;
        }
    }
    pose.rotation = rotation(ang);
    pose.centre.iter().all(|v| v.is_finite()).then_some(pose)
}
