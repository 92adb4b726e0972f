//! `dgcal export FORMAT result.json`: a stored adjustment result in the user's software's
//! form: `metashape-calibration` (calibration XML, needs the flight's camera: `--flight` and
//! `--pixel-size-um`), `patb-ori` (adjusted EO), `eo-table` (adjusted EO in `--profile`),
//! `pospac` and `inertial-explorer` (boresight and lever arm as those programs take them,
//! conventions in `crate::formats::gnss_ins`).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::adjust::AdjustmentResult;
use crate::flight::{FlightDocument, parse_document};
use crate::formats::Profile;

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// What to write (see the module doc).
    pub format: String,
    /// A result document (`dgcal adjust` output or the API's result).
    pub result: PathBuf,
    /// The flight document the result belongs to (camera, for calibration exports).
    #[arg(long)]
    pub flight: Option<PathBuf>,
    /// Pixel pitch (µm) for pixel-based calibration formats.
    #[arg(long = "pixel-size-um")]
    pub pixel_size_um: Option<f64>,
    /// EO table profile for `eo-table`: a built-in name or a TOML file.
    #[arg(long)]
    pub profile: Option<String>,
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
}

/// Runs `dgcal export`.
pub fn run(args: ExportArgs) -> ExitCode {
    match export(&args) {
        Ok(text) => {
            let written = match &args.output {
                Some(p) => std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display())),
                None => {
                    print!("{text}");
                    Ok(())
                }
            };
            match written {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("dgcal export: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Err(e) => {
            eprintln!("dgcal export: refused: {e}");
            ExitCode::FAILURE
        }
    }
}

fn read_flight(path: &std::path::Path) -> Result<FlightDocument, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_document(&bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// The export's text: the files read, then [`crate::formats::export::export`].
pub fn export(args: &ExportArgs) -> Result<String, String> {
    let bytes =
        std::fs::read(&args.result).map_err(|e| format!("{}: {e}", args.result.display()))?;
    let result: AdjustmentResult = serde_json::from_slice(&bytes)
        .map_err(|e| format!("{}: not an adjustment result: {e}", args.result.display()))?;
    let flight = args.flight.as_deref().map(read_flight).transpose()?;
    if args.format == "metashape-calibration" && flight.is_none() {
        return Err("this export needs the flight document (--flight FILE) for the camera".into());
    }
    if args.format == "metashape-calibration" && args.pixel_size_um.is_none() {
        return Err("metashape-calibration needs --pixel-size-um".into());
    }
    let profile = match args.profile.as_deref() {
        None if args.format == "eo-table" => return Err("eo-table needs --profile".into()),
        None => None,
        Some(name) if name.ends_with(".toml") => {
            let text = std::fs::read_to_string(name).map_err(|e| format!("{name}: {e}"))?;
            Some(Profile::parse(name, &text).map_err(|e| e.to_string())?)
        }
        Some(name) => Some(Profile::built_in(name).map_err(|e| e.to_string())?),
    };
    crate::formats::export::export(
        &args.format,
        &result,
        flight.as_ref(),
        args.pixel_size_um,
        profile.as_ref(),
    )
}
