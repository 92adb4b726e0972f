//! Prints the worked example of docs/conventions.md ("Geodetic frames"): one exposure in
//! ETRS89 / UTM 32N with roll, pitch, heading, reduced to ω, φ, κ in the block's L, with every
//! intermediate matrix. `cargo run --example frame_worked_example`

use dgcal::geodesy::attitude::{
    ExposureFrame, body_to_local, enu_from_ned, opk_angles, rph_rotation, rz,
};
use dgcal::geodesy::frame::{LocalFrame, matrix_from_rows, meridian_convergence};
use dgcal::geodesy::{Crs, DEFAULT_IMU_TO_CAMERA, Geodetic};
use nalgebra::Matrix3;

fn show(name: &str, m: &Matrix3<f64>) {
    println!("{name} =");
    for r in 0..3 {
        println!(
            "    [{:>14.10} {:>14.10} {:>14.10}]",
            m[(r, 0)],
            m[(r, 1)],
            m[(r, 2)]
        );
    }
}

fn main() {
    let crs = Crs::new("EPSG:25832").expect("PROJ knows ETRS89 / UTM 32N");
    let ell = crs.ellipsoid();
    // The block's origin O at 12° E, 50° N; the exposure 3 km east and 2 km north of it.
    let o = LocalFrame::at(ell, 12f64.to_radians(), 50f64.to_radians());
    let [e0, n0] = crs.from_lon_lat(o.origin.lon, o.origin.lat).unwrap();
    let doc = [e0 + 3000.0, n0 + 2000.0, 1700.0];
    let (lon, lat) = crs.to_lon_lat([doc[0], doc[1]]).unwrap();
    let g = Geodetic {
        lon,
        lat,
        h: doc[2],
    };
    let ecef = ell.to_ecef(g);
    let local = o.to_local(ecef);
    let gon = std::f64::consts::PI / 200.0;
    let rph = [0.35 * gon, -0.42 * gon, 37.5 * gon];
    println!("O: λ = 12°, φ = 50°, h = 0 on GRS80; O in UTM 32N: E = {e0:.3}, N = {n0:.3}");
    println!(
        "exposure [E, N, h] = [{:.3}, {:.3}, {:.3}] → λ = {:.9}°, φ = {:.9}°",
        doc[0],
        doc[1],
        doc[2],
        lon.to_degrees(),
        lat.to_degrees()
    );
    println!(
        "ECEF = [{:.3}, {:.3}, {:.3}] → L = [{:.3}, {:.3}, {:.3}]",
        ecef.x, ecef.y, ecef.z, local.x, local.y, local.z
    );
    println!("roll, pitch, heading = 0.35, −0.42, 37.5 gon");
    let gamma = meridian_convergence(&crs, lon, lat).unwrap();
    println!(
        "γ_i = {:.9}° (grid convergence at the exposure)",
        gamma.to_degrees()
    );
    let c_ned_b = rph_rotation(rph);
    show("C_NED←b = Rz(h)·Ry(p)·Rx(r)", &c_ned_b);
    show("C_ENU←NED", &enu_from_ned());
    let m = matrix_from_rows(&DEFAULT_IMU_TO_CAMERA);
    show("M (imu_to_camera, default)", &m);
    let c_l_enu = o.l_from_enu(lon, lat);
    show("C_L←ENU_i (earth curvature)", &c_l_enu);
    let at = ExposureFrame {
        l_from_enu: c_l_enu,
        gamma,
    };
    let r = body_to_local(dgcal::geodesy::AttitudeConvention::Rph, &m, &at, rph);
    show("R_B^L = C_L←ENU_i · C_ENU←NED · C_NED←b · M", &r);
    let a = opk_angles(&r);
    println!(
        "ω, φ, κ in L = {:.6}, {:.6}, {:.6} gon",
        a[0] / gon,
        a[1] / gon,
        a[2] / gon
    );
    let grid = opk_angles(&(rz(-gamma) * c_l_enu.transpose() * r));
    println!(
        "the same attitude as opk_grid (Rz(γ_i)ᵀ · C_ENU_i←L · R_B^L): {:.6}, {:.6}, {:.6} gon",
        grid[0] / gon,
        grid[1] / gon,
        grid[2] / gon
    );
}
