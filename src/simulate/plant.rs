//! Truth planted into a simulated flight after it was made, for what the day scenarios do not
//! plant themselves: Brown's (1971) physical deformation of the image observations and a GNSS
//! lever arm. Written from `conventions.md` with the simulator's own geometry, not the engine's.

use nalgebra::Vector3;

use super::SimulatedFlight;
use super::projection::rotation;
use super::truth::SelfCalibrationValue;

/// Brown's (Δx, Δy) in mm at image coordinates x̄, ȳ reduced to the principal point
/// (conventions.md): Δc·(x̄, ȳ)/c, Δx0, Δy0, radial K1…K3, decentring P1, P2, affinity B1, B2.
pub fn brown_deformation(values: &[(&str, f64)], c: f64, x: f64, y: f64) -> [f64; 2] {
    let r2 = x * x + y * y;
    let mut d = [0.0; 2];
    for (name, v) in values {
        let (fx, fy) = match *name {
            "dc" => (x / c, y / c),
            "dx0" => (1.0, 0.0),
            "dy0" => (0.0, 1.0),
            "k1" => (x * r2, y * r2),
            "k2" => (x * r2 * r2, y * r2 * r2),
            "k3" => (x * r2.powi(3), y * r2.powi(3)),
            "p1" => (r2 + 2.0 * x * x, 2.0 * x * y),
            "p2" => (2.0 * x * y, r2 + 2.0 * y * y),
            "b1" => (x, 0.0),
            "b2" => (y, 0.0),
            other => panic!("Brown has no parameter {other:?}"),
        };
        d[0] += v * fx;
        d[1] += v * fy;
    }
    d
}

/// Deforms every image observation by Brown's model with `values` (the engine's model adds the
/// correction to the projection, so a measurement is the ideal point plus the deformation) and
/// records them in the truth.
pub fn plant_brown(sim: &mut SimulatedFlight, values: &[(&str, f64)]) {
    let cam = &sim.document.camera;
    let (c, pp) = (cam.focal_length_mm, cam.principal_point_mm);
    for o in &mut sim.document.observations {
        let d = brown_deformation(values, c, o.xy_mm[0] - pp[0], o.xy_mm[1] - pp[1]);
        o.xy_mm = [o.xy_mm[0] + d[0], o.xy_mm[1] + d[1]];
    }
    for (name, value) in values {
        sim.truth.self_calibration.push(SelfCalibrationValue {
            set: "brown".into(),
            name: name.to_string(),
            value: *value,
        });
    }
}

/// Moves every GNSS position by R_B^L · l (the antenna sits at body offset `lever_m` from the
/// perspective centre), with the exposure's true body attitude.
pub fn plant_lever_arm(sim: &mut SimulatedFlight, lever_m: [f64; 3]) {
    let to_rad = sim.document.angle_unit.to_rad();
    let l = Vector3::from(lever_m);
    for (exp, truth) in sim.document.exposures.iter_mut().zip(&sim.truth.exposures) {
        debug_assert_eq!(exp.id, truth.id);
        if let Some(p) = &mut exp.position {
            let d = rotation(truth.attitude.map(|a| a * to_rad)) * l;
            *p = [p[0] + d.x, p[1] + d.y, p[2] + d.z];
        }
    }
}
