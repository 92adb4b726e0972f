//! Convention profiles of EO / trajectory tables (TOML): how a table is laid out and what its
//! numbers mean. A profile must state its angle set, direction and angle unit; a profile that
//! leaves one out is refused, never guessed. Built-in profiles are the files in
//! `src/formats/profiles/`, each commented with its source; `dgcal convert --list` names them.
//!
//! ```toml
//! name = "my-pos"
//! delimiter = ","            # "whitespace", "tab" or one character
//! header = "names"           # columns by header name; "none": by 1-based column number
//! angle_set = "opk"          # opk | pok | rph | rpa_novatel | ypr_drone (attitude module)
//! direction = "camera_to_world"   # or world_to_camera
//! angle_unit = "deg"         # deg | gon | rad
//! time_scale = "gps_seconds_of_week"   # informative
//! heights = "ellipsoidal"    # ellipsoidal | orthometric | altitude_linear_alteration
//! crs = "EPSG:25832"         # optional
//! boresight_in_angles = true # the angles contain a boresight: give applied_boresight
//! applied_boresight = [0.01, -0.02, 0.003]   # ΔR_P^B's angles in angle_unit (conventions.md)
//! mount = [[1,0,0],[0,-1,0],[0,0,-1]]        # imu_to_camera, body sets only
//! [columns]                  # a1 a2 a3: the set's angles in its order (roll pitch heading, …)
//! id = "name"; time = "t"; x = "E"; y = "N"; z = "h"; a1 = "omega"; a2 = "phi"; a3 = "kappa"
//! ```

use serde::{Deserialize, Serialize};

use super::attitude::{AngleSet, DEFAULT_MOUNT, Direction};
use super::error::FormatError;
use super::text::Delimiter;
use crate::flight::AngleUnit;

/// The built-in profiles: (name, TOML text).
pub const BUILT_IN: [(&str, &str); 8] = [
    ("pospac", include_str!("profiles/pospac.toml")),
    (
        "inertial-explorer",
        include_str!("profiles/inertial-explorer.toml"),
    ),
    (
        "metashape-reference",
        include_str!("profiles/metashape-reference.toml"),
    ),
    ("metashape-opk", include_str!("profiles/metashape-opk.toml")),
    ("pix4d", include_str!("profiles/pix4d.toml")),
    ("ign-opk", include_str!("profiles/ign-opk.toml")),
    ("generic", include_str!("profiles/generic.toml")),
    ("ultramap", include_str!("profiles/ultramap.toml")),
];

/// How the table names its columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeaderMode {
    Names,
    None,
}

/// What the table's third coordinate is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProfileHeights {
    Ellipsoidal,
    Orthometric,
    /// IGN: an altitude multiplied by Lambert-93's scale error (Borea's `linear_alteration`).
    AltitudeLinearAlteration,
}

/// A column by header name or by 1-based number.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ColumnRef {
    Name(String),
    Index(usize),
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Columns {
    pub id: Option<ColumnRef>,
    pub time: Option<ColumnRef>,
    pub x: Option<ColumnRef>,
    pub y: Option<ColumnRef>,
    pub z: Option<ColumnRef>,
    pub a1: Option<ColumnRef>,
    pub a2: Option<ColumnRef>,
    pub a3: Option<ColumnRef>,
    pub sigma_x: Option<ColumnRef>,
    pub sigma_y: Option<ColumnRef>,
    pub sigma_z: Option<ColumnRef>,
    pub strip: Option<ColumnRef>,
    pub camera: Option<ColumnRef>,
}

/// A profile as its TOML states it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub delimiter: String,
    #[serde(default = "default_comment")]
    pub comment: String,
    pub header: HeaderMode,
    pub angle_set: Option<AngleSet>,
    pub direction: Option<Direction>,
    pub angle_unit: Option<AngleUnit>,
    #[serde(default)]
    pub time_scale: Option<String>,
    #[serde(default)]
    pub heights: Option<ProfileHeights>,
    #[serde(default)]
    pub crs: Option<String>,
    #[serde(default)]
    pub boresight_in_angles: bool,
    #[serde(default)]
    pub applied_boresight: Option<[f64; 3]>,
    #[serde(default)]
    pub mount: Option<[[f64; 3]; 3]>,
    #[serde(default)]
    pub decimals_position: Option<usize>,
    #[serde(default)]
    pub decimals_angle: Option<usize>,
    pub columns: Columns,
}

fn default_comment() -> String {
    "#".into()
}

/// A complete, checked profile.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub file: ProfileFile,
    pub delimiter: Delimiter,
    pub angle_set: AngleSet,
    pub direction: Direction,
    pub angle_unit: AngleUnit,
    pub mount: [[f64; 3]; 3],
}

impl Profile {
    /// A built-in profile by name.
    pub fn built_in(name: &str) -> Result<Self, FormatError> {
        let (_, text) = BUILT_IN.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            FormatError::Usage(format!(
                "unknown profile {name:?}; built-in profiles: {}",
                BUILT_IN.map(|(n, _)| n).join(", ")
            ))
        })?;
        Self::parse(&format!("profiles/{name}.toml"), text)
    }

    /// A profile from its TOML text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Self, FormatError> {
        let parsed: ProfileFile = toml::from_str(text).map_err(|e| {
            let (line, column) = e
                .span()
                .map(|s| line_column(text, s.start))
                .unwrap_or((1, 1));
            FormatError::text(file, line, column, e.message().to_string())
        })?;
        parsed.check(file)
    }
}

impl ProfileFile {
    /// Refuses what the profile leaves ambiguous.
    pub fn check(self, file: &str) -> Result<Profile, FormatError> {
        let missing = |key: &str, choices: &str| {
            FormatError::file(
                file,
                format!(
                    "profile {:?} does not say `{key}` ({choices}): refused, not guessed",
                    self.name
                ),
            )
        };
        let angle_set = self
            .angle_set
            .ok_or_else(|| missing("angle_set", "opk, pok, rph, rpa_novatel or ypr_drone"))?;
        let direction = self
            .direction
            .ok_or_else(|| missing("direction", "camera_to_world or world_to_camera"))?;
        let angle_unit = self
            .angle_unit
            .ok_or_else(|| missing("angle_unit", "deg, gon or rad"))?;
        let delimiter = Delimiter::parse(&self.delimiter).ok_or_else(|| {
            FormatError::file(
                file,
                format!(
                    "delimiter {:?}: expected whitespace, tab or one character",
                    self.delimiter
                ),
            )
        })?;
        if self.columns.id.is_none() {
            return Err(missing("columns.id", "the image-id column"));
        }
        let c = &self.columns;
        let pos = [&c.x, &c.y, &c.z].iter().filter(|c| c.is_some()).count();
        let ang = [&c.a1, &c.a2, &c.a3].iter().filter(|c| c.is_some()).count();
        if pos % 3 != 0 || ang % 3 != 0 || pos + ang == 0 {
            return Err(FormatError::file(
                file,
                "columns: give x, y, z and/or all three angles a1, a2, a3",
            ));
        }
        if self.mount.is_some() && !angle_set.is_body() {
            return Err(FormatError::file(
                file,
                "mount is for body angle sets (rph, rpa_novatel) only",
            ));
        }
        let mount = self.mount.unwrap_or(DEFAULT_MOUNT);
        Ok(Profile {
            delimiter,
            angle_set,
            direction,
            angle_unit,
            mount,
            file: self,
        })
    }
}

/// 1-based line and column of byte `offset` in `text`.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_profile_is_complete() {
        for (name, _) in BUILT_IN {
            let p = Profile::built_in(name).unwrap();
            assert_eq!(p.file.name, name);
        }
    }

    #[test]
    fn a_profile_without_angle_set_or_direction_is_refused() {
        let base = "name = \"x\"\ndelimiter = \",\"\nheader = \"names\"\nangle_unit = \"deg\"\n";
        let cols = "[columns]\nid = \"n\"\na1 = \"o\"\na2 = \"p\"\na3 = \"k\"\n";
        let e = Profile::parse(
            "p.toml",
            &format!("{base}direction = \"camera_to_world\"\n{cols}"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("angle_set"), "{e}");
        let e =
            Profile::parse("p.toml", &format!("{base}angle_set = \"opk\"\n{cols}")).unwrap_err();
        assert!(e.to_string().contains("direction"), "{e}");
    }

    #[test]
    fn a_toml_error_names_line_and_column() {
        let e = Profile::parse("p.toml", "name = \"x\"\ndelimiter = ,\n").unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("p.toml: line 2, column 13:"), "{s}");
        let e = Profile::parse("p.toml", "name = \"x\"\nangle_set = \"xyz\"\n").unwrap_err();
        assert!(e.to_string().starts_with("p.toml: line 2,"), "{e}");
    }
}
