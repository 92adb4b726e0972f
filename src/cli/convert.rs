//! `dgcal convert`: production files (Metashape, PAT-B, IGN, EO tables, SBET, ODM) into one
//! `dgcal.flight/1` document (the readers: `crate::formats`). `dgcal convert --list` names
//! every format and built-in profile. The document is validated before it is written; a
//! refused conversion writes nothing and exits non-zero with the file, line and column.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::flight::{FlightDefaults, validate_document};
use crate::formats::{
    self, ConvertOptions, FormatError, InputFile, Profile, ReadOptions, profile,
    request::{ConvertRequest, GeoidSource, ProfileSource},
};

#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// The format family (`dgcal convert --list`); a file may name its own as `FORMAT:PATH`.
    #[arg(required_unless_present = "list")]
    pub format: Option<String>,
    /// The files of one flight: EO, measurements, control, camera, project.
    pub files: Vec<String>,
    /// List the formats and built-in profiles.
    #[arg(long)]
    pub list: bool,
    #[arg(long, default_value = "unknown-installation")]
    pub installation: String,
    #[arg(long = "flight-id", default_value = "flight")]
    pub flight_id: String,
    /// Calendar day of the flight, YYYY-MM-DD.
    #[arg(long, default_value = "1970-01-01")]
    pub day: String,
    /// The CRS of the coordinates (`frame.crs`: EPSG:n or a PROJ string).
    #[arg(long)]
    pub crs: Option<String>,
    /// A PROJ geoid grid (GeoTIFF, e.g. fr_ign_RAF20.tif) for formats with altitudes (IGN).
    #[arg(long)]
    pub geoid: Option<PathBuf>,
    /// A constant geoid undulation N (m), h = H + N, for formats with altitudes (IGN).
    #[arg(long = "geoid-undulation-m")]
    pub geoid_undulation_m: Option<f64>,
    /// EO table profile: a built-in name or a TOML file.
    #[arg(long)]
    pub profile: Option<String>,
    /// The boresight contained in an EO export's angles, `ω,φ,κ` in the profile's unit.
    #[arg(
        long = "applied-boresight",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub applied_boresight: Option<Vec<f64>>,
    /// Pixel pitch (µm) for cameras given in pixels only (IGN camera, calibration XML).
    #[arg(long = "pixel-size-um")]
    pub pixel_size_um: Option<f64>,
    /// A priori σ of the image measurements (µm); default the file's or 1 pixel.
    #[arg(long = "sigma-image-um")]
    pub sigma_image_um: Option<f64>,
    /// SBET lever arm IMU → perspective centre, `x,y,z` m in the IMU axes (fwd, right, down).
    #[arg(
        long = "lever-arm",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub lever_arm: Option<Vec<f64>>,
    /// PAT-B image unit where no .pro says it: `um` or `mm`.
    #[arg(long = "patb-unit")]
    pub patb_unit: Option<String>,
    /// The Metashape chunk label, where the project has several.
    #[arg(long)]
    pub chunk: Option<String>,
    /// The document's angle unit.
    #[arg(long = "angle-unit", default_value = "deg")]
    pub angle_unit: String,
    /// Where to write the flight document (stdout without it).
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
}

/// `dgcal convert --list`.
pub fn listing() -> String {
    let mut s = String::from("formats:\n");
    for (name, what) in formats::FORMATS {
        s.push_str(&format!("  {name:<22} {what}\n"));
    }
    s.push_str("EO table profiles (--profile NAME, or a TOML file):\n");
    for (name, _) in profile::BUILT_IN {
        let description = Profile::built_in(name)
            .map(|p| p.file.description)
            .unwrap_or_default();
        s.push_str(&format!("  {name:<22} {description}\n"));
    }
    s
}

fn read_inputs(args: &ConvertArgs) -> Result<Vec<InputFile>, String> {
    let known: Vec<&str> = formats::FORMATS.iter().map(|f| f.0).collect();
    let mut out = Vec::new();
    for f in &args.files {
        let (format, path) = match f.split_once(':') {
            Some((fmt, path)) if known.contains(&fmt) => (Some(fmt.to_string()), path),
            _ => (None, f.as_str()),
        };
        let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
        out.push(InputFile {
            name: path.to_string(),
            bytes,
            format,
        });
    }
    if out.is_empty() {
        return Err("no input files".into());
    }
    Ok(out)
}

/// The flags as a [`ConvertRequest`] (the multipart ingest builds the same from its fields);
/// the geoid grid and a profile file are read here.
fn options(args: &ConvertArgs) -> Result<(ReadOptions, ConvertOptions), FormatError> {
    let geoid = match (&args.geoid, args.geoid_undulation_m) {
        (Some(path), None) => Some(GeoidSource::Grid {
            name: path.display().to_string(),
            bytes: std::fs::read(path)
                .map_err(|e| FormatError::Usage(format!("{}: {e}", path.display())))?,
        }),
        (None, Some(n)) => Some(GeoidSource::Constant(n)),
        (None, None) => None,
        (Some(_), Some(_)) => {
            return Err(FormatError::Usage(
                "give --geoid or --geoid-undulation-m, not both".into(),
            ));
        }
    };
    let profile = match &args.profile {
        None => None,
        Some(p) if p.ends_with(".toml") => Some(ProfileSource::File {
            name: p.clone(),
            text: std::fs::read_to_string(p)
                .map_err(|e| FormatError::Usage(format!("{p}: {e}")))?,
        }),
        Some(name) => Some(ProfileSource::Named(name.clone())),
    };
    let triple = |flag: &str, v: &Option<Vec<f64>>| -> Result<Option<[f64; 3]>, FormatError> {
        match v.as_deref() {
            None => Ok(None),
            Some([a, b, c]) => Ok(Some([*a, *b, *c])),
            Some(_) => Err(FormatError::Usage(format!(
                "--{flag}: expected three numbers a,b,c"
            ))),
        }
    };
    ConvertRequest {
        installation: args.installation.clone(),
        flight_id: args.flight_id.clone(),
        day: args.day.clone(),
        crs: args.crs.clone(),
        geoid,
        profile,
        applied_boresight: triple("applied-boresight", &args.applied_boresight)?,
        pixel_size_um: args.pixel_size_um,
        sigma_image_um: args.sigma_image_um,
        lever_arm: triple("lever-arm", &args.lever_arm)?,
        patb_unit: args.patb_unit.clone(),
        chunk: args.chunk.clone(),
        angle_unit: args.angle_unit.clone(),
    }
    .options()
}

/// Runs `dgcal convert`.
pub fn run(args: ConvertArgs) -> ExitCode {
    if args.list {
        print!("{}", listing());
        return ExitCode::SUCCESS;
    }
    match convert(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dgcal convert: refused: {e}");
            ExitCode::FAILURE
        }
    }
}

fn convert(args: &ConvertArgs) -> Result<(), String> {
    let format = args.format.clone().unwrap_or_default();
    let files = read_inputs(args)?;
    let (read, options) = options(args).map_err(|e| e.to_string())?;
    let (doc, notes) =
        formats::convert(&format, &files, &read, &options).map_err(|e| e.to_string())?;
    validate_document(&doc, &FlightDefaults::default())
        .map_err(|e| format!("the converted document is not valid: {e}"))?;
    for n in notes {
        eprintln!("note: {n}");
    }
    let json = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
    match &args.output {
        Some(path) => {
            std::fs::write(path, json + "\n").map_err(|e| format!("{}: {e}", path.display()))
        }
        None => {
            println!("{json}");
            Ok(())
        }
    }
}
