//! Malformed files of every format: the error names the file, the line and column (or the XML
//! element path and its position) and what was expected; ambiguities are refused.

use dgcal::formats::eo_table::{TableOptions, read as read_table};
use dgcal::formats::metashape::{MetashapeCalibration, ProjectOptions, read_project};
use dgcal::formats::{self, ConvertOptions, InputFile, Profile, ReadOptions, ign, odm, patb, sbet};

fn file(name: &str, text: &str) -> InputFile {
    InputFile {
        name: name.into(),
        bytes: text.as_bytes().to_vec(),
        format: None,
    }
}

#[track_caller]
fn starts(err: impl std::fmt::Display, prefix: &str) {
    let s = err.to_string();
    assert!(s.starts_with(prefix), "expected {prefix:?}…, got {s:?}");
}

#[test]
fn eo_tables() {
    let p = Profile::built_in("generic").unwrap();
    let o = TableOptions::default();
    let e = read_table(
        "eo.csv",
        b"name,x,y,z,omega,phi,kappa\nA,1,2,3,0,0,0\nB,1,2,x3,0,0,0\n",
        &p,
        &o,
    )
    .unwrap_err();
    starts(
        e,
        "eo.csv: line 3, column 7: expected z (a finite number), found \"x3\"",
    );
    let e = read_table("eo.csv", b"name,x,y,z,omega,phi\nA,1,2,3,0,0\n", &p, &o).unwrap_err();
    starts(
        e,
        "eo.csv: line 1, column 1: header: expected a column named \"kappa\"",
    );
    let e = read_table(
        "eo.csv",
        b"name,x,y,z,omega,phi,kappa\nA,1,2,3,0,0\n",
        &p,
        &o,
    )
    .unwrap_err();
    starts(
        e,
        "eo.csv: line 2, column 12: expected kappa (field 7), found the end of the line",
    );
    let e = read_table(
        "eo.csv",
        b"name,x,y,z,omega,phi,kappa\nA,1,2,3,0,0,0\nA,1,2,3,0,0,0\n",
        &p,
        &o,
    )
    .unwrap_err();
    starts(
        e,
        "eo.csv: line 3, column 1: duplicate image id \"A\" (first on line 2)",
    );
    let e = read_table("eo.csv", b"x,y\n1,2\n", &p, &o).unwrap_err();
    starts(
        e,
        "eo.csv: line 1, column 1: expected a header line with the column \"name\"",
    );
}

#[test]
fn profiles() {
    let e = Profile::parse(
        "mine.toml",
        "name = \"m\"\ndelimiter = \",\"\nheader = \"names\"\nangle_set = \"opk\"\nangle_unit = \"deg\"\n[columns]\nid = \"n\"\na1 = \"o\"\na2 = \"p\"\na3 = \"k\"\n",
    )
    .unwrap_err();
    starts(e, "mine.toml: profile \"m\" does not say `direction`");
    let e = Profile::parse(
        "mine.toml",
        "name = \"m\"\ndelimiter = \",\"\nheader = \"sometimes\"\n",
    )
    .unwrap_err();
    starts(e, "mine.toml: line 3, column 10:");
}

#[test]
fn patb() {
    let e = patb::read_im(
        "a.im",
        b"1001 305.0\nP1 10.0 abc\n-99\n",
        patb::ImageUnit::Micron,
    )
    .unwrap_err();
    starts(
        e,
        "a.im: line 2, column 9: expected the image y (a finite number), found \"abc\"",
    );
    let e = patb::read_im("a.im", b"1001\nP1 10.0 20.0 7\n", patb::ImageUnit::Micron).unwrap_err();
    starts(
        e,
        "a.im: line 2, column 14: expected `point_id x y`, found more fields",
    );
    let e = patb::read_con("a.con", b"P1 1 2\n-99\n").unwrap_err();
    starts(
        e,
        "a.con: line 1, column 7: expected Z (field 4), found the end of the line",
    );
    let e = patb::read_ori("a.ori", b"1001 1 2 3\n1 0 0 0 1\n").unwrap_err();
    starts(
        e,
        "a.ori: line 1, column 11: expected two more records with the rotation matrix",
    );
    let e = patb::read_ori("a.ori", b"1001 1 2 3\n1 0 0 0 2\n0 0 0 1\n").unwrap_err();
    starts(e, "a.ori: line 2, column 1: expected a rotation matrix");
    // A .im without the .pro that states its unit is refused (µm and mm differ by 1000).
    let e = formats::read_parts(
        "patb",
        &[file("a.im", "1001\nP1 1 2\n-99\n")],
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("unit"), "{e}");
}

#[test]
fn ign() {
    let e = ign::read_mes("t.mes", b"\r\n\"1003\" IMG 24042.25 14781.17 9\r\n").unwrap_err();
    starts(
        e,
        "t.mes: line 2, column 30: expected `point image column row`, found more fields",
    );
    let e = ign::read_app("g.app", b"\"1003\" 13 815601.510 6283629.280\r\n").unwrap_err();
    starts(
        e,
        "g.app: line 1, column 33: expected h (field 5), found the end of the line",
    );
    let e = ign::read_camera(
        "c.txt",
        b"Name = C\nPPAx = 13210.00\nPPAy = 85O2\nfocal = 30975\nwidth = 26460\nheight = 17004\n",
        Some(0.004),
    )
    .unwrap_err();
    starts(
        e,
        "c.txt: line 3, column 8: expected ppay as a number, found \"85O2\"",
    );
    let e = ign::read_camera(
        "c.txt",
        b"Name = C\nPPAx = 1\nPPAy = 1\nfocal = 3\nwidth = 2\nheight = 2\n",
        None,
    )
    .unwrap_err();
    assert!(e.to_string().contains("--pixel-size-um"), "{e}");
}

#[test]
fn odm() {
    let e = odm::read("gcp_list.txt", b"WGS84 UTM 99Q\n").unwrap_err();
    starts(e, "gcp_list.txt: line 1, column 1: expected a projection");
    let e = odm::read(
        "gcp_list.txt",
        b"EPSG:32632\n500000 5400000 100 12.5 oops img1.jpg gcp1\n",
    )
    .unwrap_err();
    starts(
        e,
        "gcp_list.txt: line 2, column 25: expected im_y (pixels) (a finite number)",
    );
    // Latitude first under a longitude-first header: refused, not swapped.
    let e = odm::read(
        "gcp_list.txt",
        b"WGS84 longlat\n46.84 -91.99 198.6 1024 768 img1.jpg gcp1\n",
    )
    .unwrap_err();
    starts(
        e,
        "gcp_list.txt: line 2, column 1: a geographic header takes longitude first",
    );
}

#[test]
fn metashape() {
    let doc = "<?xml version=\"1.0\"?>\n<document version=\"1.2.0\">\n <chunks>\n  <chunk>\n   <sensors>\n    <sensor id=\"0\">\n     \
               <property name=\"pixel_width\" value=\"0.006\"/>\n     <calibration class=\"initial\">\n      \
               <resolution width=\"100\"/>\n     </calibration>\n    </sensor>\n   </sensors>\n  </chunk>\n </chunks>\n</document>\n";
    let e = read_project("p.xml", doc.as_bytes(), &ProjectOptions::default()).unwrap_err();
    starts(
        e,
        "p.xml: element document/chunks/chunk/sensors/sensor/calibration/resolution (line 9, column 7): expected attribute height",
    );
    let e = MetashapeCalibration::read(
        "c.xml",
        b"<calibration>\n  <f>12a</f><width>10</width><height>10</height>\n</calibration>",
    )
    .unwrap_err();
    starts(
        e,
        "c.xml: element calibration/f (line 2, column 3): expected 1 numbers, found \"12a\"",
    );
    let e =
        MetashapeCalibration::read("c.xml", b"<calibration>\n  <f>1</f>\n</calib>").unwrap_err();
    starts(e, "c.xml: line 3, column");
    let e = read_project("p.psz", b"PK\x03\x04garbage", &ProjectOptions::default()).unwrap_err();
    starts(e, "p.psz: not a readable zip archive");
}

#[test]
fn sbet_and_events() {
    let e = sbet::read("t.out", &[0u8; 136 * 2 + 5]).unwrap_err();
    starts(e, "t.out: record 2 (byte 272): expected 136-byte records");
    let mut bytes = sbet::write(&[
        sbet::SbetRecord {
            time_s: 2.0,
            ..Default::default()
        },
        sbet::SbetRecord {
            time_s: 1.0,
            ..Default::default()
        },
    ]);
    let e = sbet::read("t.out", &bytes).unwrap_err();
    starts(e, "t.out: record 1 (byte 136): expected increasing times");
    bytes[8..16].copy_from_slice(&f64::NAN.to_le_bytes());
    let e = sbet::read("t.out", &bytes).unwrap_err();
    starts(
        e,
        "t.out: record 0 (byte 8): field 2 is not a finite number",
    );
    let e = sbet::read_events("ev.txt", b"# id time\n1001 12.5\n1002 1e\n").unwrap_err();
    starts(
        e,
        "ev.txt: line 3, column 6: expected the event time (s) (a finite number)",
    );
}

#[test]
fn ambiguous_combinations_are_refused() {
    let generic = Profile::built_in("generic").unwrap();
    let read = ReadOptions {
        profile: Some(generic),
        patb_unit: Some(patb::ImageUnit::Micron),
        ..Default::default()
    };
    let camera =
        "PROJECT t\nIMAGE_UNITS MICRONS\nCAMERA_ID c\nFOCAL_LENGTH_MM 100\nFORMAT_MM 60 60\n";
    let eo = "name,x,y,z,omega,phi,kappa\n1001,0,0,1000,0,0,0\n";
    // An image measured but absent from the EO.
    let inputs = [
        file("cam.pro", camera),
        InputFile {
            format: Some("eo-table".into()),
            ..file("eo.csv", eo)
        },
        file("m.im", "1001\nP1 1 2\n-99\n1002\nP1 3 4\n-99\n"),
    ];
    let e = formats::convert("patb", &inputs, &read, &ConvertOptions::default()).unwrap_err();
    starts(
        e,
        "m.im: line 5: image \"1002\" is measured but has no exposure in the EO",
    );
    // The same exposure id from two files.
    let inputs = [
        file("cam.pro", camera),
        InputFile {
            format: Some("eo-table".into()),
            ..file("eo.csv", eo)
        },
        InputFile {
            format: Some("eo-table".into()),
            ..file("eo2.csv", eo)
        },
    ];
    let e = formats::convert("patb", &inputs, &read, &ConvertOptions::default()).unwrap_err();
    starts(
        e,
        "eo2.csv: line 2: duplicate exposure id \"1001\" (first at eo.csv: line 2)",
    );
    // No camera at all.
    let inputs = [InputFile {
        format: Some("eo-table".into()),
        ..file("eo.csv", eo)
    }];
    let e = formats::convert("patb", &inputs, &read, &ConvertOptions::default()).unwrap_err();
    starts(e, "no camera");
    // A table without a profile.
    let inputs = [file("eo.csv", eo)];
    let e = formats::convert(
        "eo-table",
        &inputs,
        &ReadOptions::default(),
        &ConvertOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("needs a profile"), "{e}");
}
