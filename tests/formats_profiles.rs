//! Angle conventions of every built-in EO profile, on vectors worked by hand (the comments),
//! read through the real table reader. dgcal's ω, φ, κ: R = Rx(ω)·Ry(φ)·Rz(κ) maps camera
//! vectors into east-north-up (conventions.md); κ = +90° is a camera whose x axis (the flight
//! direction) points north.

use dgcal::formats::Profile;
use dgcal::formats::eo_table::{TableOptions, read};

const D: f64 = std::f64::consts::PI / 180.0;

/// Reads one row in `profile` and returns ω, φ, κ in degrees.
fn opk(profile: &str, table: &str, options: &TableOptions) -> [f64; 3] {
    let p = Profile::built_in(profile).unwrap();
    let parts =
        read("t", table.as_bytes(), &p, options).unwrap_or_else(|e| panic!("{profile}: {e}"));
    parts.exposures[0].attitude_rad.unwrap().map(|a| a / D)
}

#[track_caller]
fn close(got: [f64; 3], want: [f64; 3]) {
    for i in 0..3 {
        assert!(
            (got[i] - want[i]).abs() < 1e-9,
            "got {got:?}, want {want:?}"
        );
    }
}

#[test]
fn inertial_explorer_roll_pitch_azimuth() {
    let t = |r: f64, p: f64, a: f64| {
        format!(
            "Event GPSTime Easting Northing H-Ell Roll Pitch Azimuth\n1 100.0 0 0 1000 {r} {p} {a}\n"
        )
    };
    let o = TableOptions::default();
    // Level, azimuth 0 (north): camera x points north → ω = φ = 0, κ = 90°.
    close(
        opk("inertial-explorer", &t(0.0, 0.0, 0.0), &o),
        [0.0, 0.0, 90.0],
    );
    // Azimuth 90° (east): camera x east → κ = 0.
    close(
        opk("inertial-explorer", &t(0.0, 0.0, 90.0), &o),
        [0.0, 0.0, 0.0],
    );
    // Roll 10° (right wing down) flying north. R = Ry(10°)·M' with M' = [[0,−1,0],[1,0,0],[0,0,1]]
    // (camera x → forward = IE y, camera y → left = −IE x, camera z → up):
    // columns Ry·(0,1,0) = (0,1,0), Ry·(−1,0,0) = (−c,0,s), Ry·(0,0,1) = (s,0,c), so
    // R = [[0,−c,s],[1,0,0],[0,s,c]]: φ = asin(r13) = 10°, ω = atan2(−r23, r33) = 0,
    // κ = atan2(−r12, r11) = atan2(c, 0) = 90°.
    close(
        opk("inertial-explorer", &t(10.0, 0.0, 0.0), &o),
        [0.0, 10.0, 90.0],
    );
    // Pitch 5° (nose up) flying north: R = Rx(5°)·M' = [[0,−1,0],[c,0,−s],[s,0,c]]:
    // φ = asin(0) = 0, ω = atan2(s, c) = 5°, κ = atan2(1, 0) = 90°.
    close(
        opk("inertial-explorer", &t(0.0, 5.0, 0.0), &o),
        [5.0, 0.0, 90.0],
    );
}

#[test]
fn pospac_export_angles_lose_the_applied_boresight() {
    let t = |k: f64| {
        format!(
            "(position in Meters, orientation in Degrees)\nID\tTIME(s)\tEASTING\tNORTHING\tELLIPSOID HEIGHT\tOMEGA\tPHI\tKAPPA\n\
             1001\t564155.65\t0\t0\t1000\t0\t0\t{k}\n"
        )
    };
    // No boresight typed in: the angles are the body attitude.
    let none = TableOptions {
        applied_boresight: Some([0.0; 3]),
        crs: None,
    };
    close(opk("pospac", &t(0.0), &none), [0.0, 0.0, 0.0]);
    // Boresight κ = 90° typed in: the export's R = R_B·Rz(90°); an export κ = 90° is R_B = I,
    // an export κ = 0 is R_B = Rz(−90°), κ = −90°.
    let b = TableOptions {
        applied_boresight: Some([0.0, 0.0, 90.0]),
        crs: None,
    };
    close(opk("pospac", &t(90.0), &b), [0.0, 0.0, 0.0]);
    close(opk("pospac", &t(0.0), &b), [0.0, 0.0, -90.0]);
}

#[test]
fn metashape_reference_yaw_pitch_roll_is_the_drone_convention() {
    let t = |y: f64, p: f64, r: f64| {
        format!(
            "# Cameras (1)\n#Label,X/Easting,Y/Northing,Z/Altitude,Yaw,Pitch,Roll\nIMG_1,0,0,100,{y},{p},{r}\n"
        )
    };
    let o = TableOptions::default();
    // (0, 0, 0): looking down, image top north: R = I.
    close(
        opk("metashape-reference", &t(0.0, 0.0, 0.0), &o),
        [0.0, 0.0, 0.0],
    );
    // Yaw 90° (image top east, clockwise): R = Rz(−90°) → κ = −90°.
    close(
        opk("metashape-reference", &t(90.0, 0.0, 0.0), &o),
        [0.0, 0.0, -90.0],
    );
    // Pitch 10° towards the image top: R = Rx(10°) → ω = 10°. Roll 10°: R = Ry(10°) → φ = 10°.
    close(
        opk("metashape-reference", &t(0.0, 10.0, 0.0), &o),
        [10.0, 0.0, 0.0],
    );
    close(
        opk("metashape-reference", &t(0.0, 0.0, 10.0), &o),
        [0.0, 10.0, 0.0],
    );
    // Yaw 90°, pitch 10°: R = Rz(−90°)·Rx(10°) = [[0,c,−s],[−1,0,0],[0,s,c]]:
    // φ = asin(−s) = −10°, ω = atan2(0, c) = 0, κ = atan2(−c, 0) = −90°.
    close(
        opk("metashape-reference", &t(90.0, 10.0, 0.0), &o),
        [0.0, -10.0, -90.0],
    );
}

#[test]
fn opk_tables_pass_their_angles_through() {
    let o = TableOptions::default();
    // Camera-to-world ω φ κ in degrees: R = Rx·Ry·Rz as in dgcal, so the numbers are dgcal's.
    close(
        opk(
            "generic",
            "name,x,y,z,omega,phi,kappa\nA,1,2,3,1.5,-2.5,33\n",
            &o,
        ),
        [1.5, -2.5, 33.0],
    );
    close(
        opk(
            "pix4d",
            "imageName X Y Z Omega Phi Kappa\nA 1 2 3 1.5 -2.5 33\n",
            &o,
        ),
        [1.5, -2.5, 33.0],
    );
    close(
        opk(
            "metashape-opk",
            "# CoordinateSystem: LOCAL\n#Label\tX/Easting\tY/Northing\tZ/Altitude\tOmega\tPhi\tKappa\tr11\nA\t1\t2\t3\t1.5\t-2.5\t33\t1\n",
            &o,
        ),
        [1.5, -2.5, 33.0],
    );
    let ign =
        "NOM\tX\tY\tZ\tO\tP\tK\tCAMERA\r\nA 814975.9 6283986.1 1771.3 -0.245 -0.069 0.836 UCE\r\n";
    close(opk("ign-opk", ign, &o), [-0.245, -0.069, 0.836]);
}

#[test]
fn ultramap_phi_omega_kappa_order() {
    // UltraMap: R = Ry(φ)·Rx(ω)·Rz(κ). With φ = 90°, ω = 90°, κ = 0:
    // Ry(90°)·Rx(90°) = [[0,1,0],[0,0,−1],[−1,0,0]]; in dgcal's order φ = asin(r13) = 0,
    // ω = atan2(−r23, r33) = atan2(1, 0) = 90°, κ = atan2(−r12, r11) = −90°
    // (check: Rx(90°)·Rz(−90°) gives the same matrix).
    let t = "Image X Y Z Phi Omega Kappa\nA 0 0 0 90 90 0\n";
    close(
        opk("ultramap", t, &TableOptions::default()),
        [90.0, 0.0, -90.0],
    );
}

#[test]
fn a_world_to_camera_table_is_transposed() {
    // A profile saying world_to_camera: κ = 30° there is R_P^L = Rz(30°)ᵀ = Rz(−30°).
    let p = Profile::parse(
        "w2c.toml",
        "name = \"w2c\"\ndelimiter = \",\"\nheader = \"names\"\nangle_set = \"opk\"\n\
         direction = \"world_to_camera\"\nangle_unit = \"gon\"\n[columns]\nid = \"n\"\n\
         a1 = \"o\"\na2 = \"p\"\na3 = \"k\"\n",
    )
    .unwrap();
    let parts = read(
        "t",
        b"n,o,p,k\nA,0,0,33.3333333333\n",
        &p,
        &TableOptions::default(),
    )
    .unwrap();
    let k = parts.exposures[0].attitude_rad.unwrap()[2] / D;
    assert!((k + 30.0).abs() < 1e-8, "{k}");
}
