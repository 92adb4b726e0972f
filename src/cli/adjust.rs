//! `dgcal adjust`: one flight to stdout (or `-o FILE`), or many flights / a folder into
//! `--out DIR` as `<flight_id>.result.json`, adjusted in parallel on all cores.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rayon::prelude::*;

use crate::adjust::points_detail::{self, PointsDetail};
use crate::adjust::{AdjustmentResult, adjust};
use crate::flight::{FlightDefaults, SelfCalibrationSpec, parse_document, validate_document};

#[derive(Debug, clap::Args)]
pub struct AdjustArgs {
    /// Flight documents (dgcal.flight/1) or folders holding `*.json` flight documents.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Write the single result here instead of stdout.
    #[arg(short = 'o', long = "output", conflicts_with = "out")]
    pub output: Option<PathBuf>,
    /// Write `<flight_id>.result.json` per flight into this folder (batch form).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Baarda data snooping with iterative removal (overrides the document).
    #[arg(long)]
    pub snoop: bool,
    /// Self-calibration sets, e.g. `ebner12`, `brown`, `none` (overrides the document).
    #[arg(long = "self-calibration", value_delimiter = ',')]
    pub self_calibration: Option<Vec<String>>,
    /// Eliminate insignificant offsets, drifts and self-calibration terms.
    #[arg(long)]
    pub eliminate: bool,
    /// Estimate variance components per observation group.
    #[arg(long)]
    pub variance_components: bool,
    /// Compact JSON instead of pretty-printed.
    #[arg(long)]
    pub compact: bool,
    /// The per-point section: `all` (every object point), `summary` (counts, σ statistics,
    /// the least precise points), `none`, or `auto`: all up to 10,000 points, else summary.
    #[arg(long, default_value = "auto", value_parser = ["auto", "all", "summary", "none"])]
    pub points: String,
    /// Print the time of each phase (read, parse, validate, the engine's steps, serialise) to
    /// stderr as it ends.
    #[arg(long)]
    pub timings: bool,
}

/// Reads, validates with the command-line overrides and adjusts one document.
pub fn adjust_file(path: &Path, args: &AdjustArgs) -> Result<AdjustmentResult, String> {
    let bytes = tracing::debug_span!("read")
        .in_scope(|| std::fs::read(path))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut doc = tracing::debug_span!("parse")
        .in_scope(|| parse_document(&bytes))
        .map_err(|e| format!("{}: refused: {e}", path.display()))?;
    drop(bytes);
    let adj = doc.adjustment.get_or_insert_with(Default::default);
    if args.snoop {
        adj.snooping = Some(true);
    }
    if args.eliminate {
        adj.eliminate_insignificant = Some(true);
    }
    if args.variance_components {
        adj.variance_components = Some(true);
    }
    if let Some(sets) = &args.self_calibration {
        adj.self_calibration = Some(
            // Validated with the document's rules: `none` alone, or sets.
            sets.iter()
                .map(|s| SelfCalibrationSpec::Set(s.clone()))
                .collect(),
        );
    }
    let flight = tracing::debug_span!("validate")
        .in_scope(|| validate_document(&doc, &FlightDefaults::default()))
        .map_err(|e| format!("{}: refused: {e}", path.display()))?;
    drop(doc);
    // A panic in the engine fails this flight, not the batch.
    let mut result =
        std::panic::catch_unwind(|| tracing::debug_span!("adjust").in_scope(|| adjust(&flight)))
            .map_err(|_| {
                format!(
                    "{}: internal error in the adjustment engine",
                    path.display()
                )
            })?
            .map_err(|e| format!("{}: {e}", path.display()))?;
    let detail = match args.points.as_str() {
        "auto" => PointsDetail::auto(result.object_points.len()),
        // The parser admits only `auto` and the detail names.
        name => PointsDetail::parse(name).unwrap_or(PointsDetail::All),
    };
    points_detail::apply(&mut result, detail);
    Ok(result)
}

fn collect_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| format!("{}: {e}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("");
                    name.ends_with(".json")
                        && !name.ends_with(".truth.json")
                        && !name.ends_with(".result.json")
                })
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn to_json(result: &AdjustmentResult, compact: bool) -> String {
    let _span = tracing::debug_span!("serialise").entered();
    let s = if compact {
        serde_json::to_string(result)
    } else {
        serde_json::to_string_pretty(result)
    };
    s.unwrap_or_else(|e| format!("{{\"error\": \"serialisation failed: {e}\"}}"))
}

pub fn run(args: AdjustArgs) -> ExitCode {
    if args.timings {
        // Each span's busy time as it closes; `RUST_LOG`, where set, replaces the filter.
        let filter = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("dgcal=debug"));
        let _already = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_span_events(tracing_subscriber::fmt::format::FmtSpan::CLOSE)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .with_writer(std::io::stderr)
            .try_init();
    }
    let files = match collect_inputs(&args.inputs) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("dgcal adjust: {e}");
            return ExitCode::FAILURE;
        }
    };
    let Some(dir) = &args.out else {
        if files.len() != 1 {
            eprintln!("dgcal adjust: {} inputs need --out DIR", files.len());
            return ExitCode::FAILURE;
        }
        return match adjust_file(&files[0], &args) {
            Ok(result) => {
                let text = to_json(&result, args.compact);
                let written = match &args.output {
                    Some(o) => {
                        std::fs::write(o, text + "\n").map_err(|e| format!("{}: {e}", o.display()))
                    }
                    None => {
                        use std::io::Write;
                        writeln!(std::io::stdout(), "{text}").map_err(|e| e.to_string())
                    }
                };
                match written {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("dgcal adjust: {e}");
                        ExitCode::FAILURE
                    }
                }
            }
            Err(e) => {
                eprintln!("dgcal adjust: {e}");
                ExitCode::FAILURE
            }
        };
    };
    if let Err(e) = std::fs::create_dir_all(dir) {
        eprintln!("dgcal adjust: {}: {e}", dir.display());
        return ExitCode::FAILURE;
    }
    let started = std::time::Instant::now();
    let failures: Vec<String> = files
        .par_iter()
        .filter_map(|f| match adjust_file(f, &args) {
            Ok(result) => {
                let path = dir.join(format!("{}.result.json", result.flight_id));
                std::fs::write(&path, to_json(&result, args.compact) + "\n")
                    .err()
                    .map(|e| format!("{}: {e}", path.display()))
            }
            Err(e) => Some(e),
        })
        .collect();
    for f in &failures {
        eprintln!("dgcal adjust: {f}");
    }
    eprintln!(
        "dgcal adjust: {} of {} flights adjusted in {:.3} s",
        files.len() - failures.len(),
        files.len(),
        started.elapsed().as_secs_f64()
    );
    if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
