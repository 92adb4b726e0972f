//! `dgcal simulate`: writes simulated flights as `DIR/<flight_id>.flight.json` with their truth
//! as `DIR/<flight_id>.truth.json` (the simulator: `crate::simulate`).

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};

use crate::flight::{AttitudeConvention, FlightDefaults, GroupMode, validate_document};
use crate::geodesy::{CrsKind, with_crs};
use crate::simulate::{
    BlockOptions, CameraModel, GeodeticOutput, GnssInsNoise, NoiseScale, PaperOptions,
    SimulatedFlight, StripDirection, block, paper_days, write_in_frame,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Scenario {
    /// The seed paper's calibration days: two opposite strips of 7 RMK Top30 images, 21 GCPs.
    Paper,
    /// One large digital-frame block (default 10 strips × 100 images, ~400 ties per image).
    Block,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Camera {
    /// RMK Top30, c = 305 mm, 230 × 230 mm.
    RmkTop30,
    /// RMK Top15 wide-angle, c = 153 mm, 230 × 230 mm.
    RmkTop15,
    /// Digital frame (UltraCam-like), c = 100.5 mm, 67.4 × 103.9 mm.
    DigitalFrame,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Direction {
    E,
    W,
    N,
    S,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Attitude {
    /// ω, φ, κ relative to the grid (map projection) at each exposure.
    OpkGrid,
    /// ω, φ, κ relative to each exposure's east-north-up frame.
    OpkLocal,
    /// INS roll, pitch, true heading with the default mounting.
    Rph,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DriftGroup {
    Block,
    Strip,
}

/// Write simulated calibration flights with their truth.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    #[arg(long, value_enum, default_value = "paper")]
    pub scenario: Scenario,
    /// Number of calibration days (paper scenario).
    #[arg(long, default_value_t = 8)]
    pub days: usize,
    /// Seed of every random draw: the same seed gives the same files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Write the documents in this CRS (EPSG code or PROJ string) with a `frame`: the
    /// simulated world is placed on the ellipsoid at `--site`, truth in ECEF.
    #[arg(long)]
    pub crs: Option<String>,
    /// Attitude convention of the written documents (with `--crs`; default: opk_grid for a
    /// projected CRS, opk_local otherwise).
    #[arg(long, value_enum)]
    pub attitude: Option<Attitude>,
    /// LAT,LON (degrees) under the block's centre (with `--crs`).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "50,12"
    )]
    pub site: Vec<f64>,
    /// Write orthometric heights H = h − N with this constant geoid undulation N (m).
    #[arg(long, allow_hyphen_values = true)]
    pub geoid_undulation: Option<f64>,
    #[command(flatten)]
    pub options: Box<ScenarioArgs>,
}

/// What a scenario may be tuned by; each unset option keeps the scenario's default.
#[derive(Debug, clap::Args)]
pub struct ScenarioArgs {
    /// Number of strips (alternating east and west).
    #[arg(long)]
    pub strips: Option<usize>,
    /// Paper scenario: the strips' directions, e.g. `e,w,n,s` (overrides --strips).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub directions: Option<Vec<Direction>>,
    /// Images per strip (paper default 7, block default 100).
    #[arg(long)]
    pub images_per_strip: Option<usize>,
    /// Tie observations per image.
    #[arg(long)]
    pub tie_points: Option<usize>,
    /// Number of GCPs given role `check`.
    #[arg(long)]
    pub check_points: Option<usize>,
    /// Number of planted blunders.
    #[arg(long)]
    pub blunders: Option<usize>,
    /// Blunder size (µm).
    #[arg(long)]
    pub blunder_um: Option<f64>,
    #[arg(long, value_enum)]
    pub camera: Option<Camera>,
    /// Multiplies every noise level (0 = noiseless; a priori sigmas stay nominal).
    #[arg(long)]
    pub noise_scale: Option<f64>,
    /// Installation id written into the documents.
    #[arg(long)]
    pub installation: Option<String>,
    /// Paper scenario: GNSS/INS noise of 0.1 m / 0.005 gon every day (the a priori values)
    /// instead of the per-day values of the paper's tables 2 and 3.
    #[arg(long)]
    pub fixed_gnss_ins_noise: bool,
    /// Paper scenario: no 18 February κ jump.
    #[arg(long)]
    pub no_kappa_jump: bool,
    /// Paper scenario: film deformation maximum (µm); 0 for none.
    #[arg(long)]
    pub deformation_um: Option<f64>,
    /// Paper scenario: GNSS position drift a1,b1,c1 (m/s).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub position_drift: Option<Vec<f64>>,
    /// Paper scenario: attitude drift u1,v1,w1 (gon/s).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub attitude_drift: Option<Vec<f64>>,
    /// Paper scenario: whether drifts belong to the block or to each strip.
    #[arg(long, value_enum, default_value = "block")]
    pub drift_group: DriftGroup,
}

pub fn run(args: SimulateArgs) -> ExitCode {
    match simulate(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dgcal simulate: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn simulate(command: &SimulateArgs) -> anyhow::Result<()> {
    let args = &*command.options;
    if let Some(s) = args.noise_scale {
        if !(s.is_finite() && s >= 0.0) {
            bail!("--noise-scale must be a finite number ≥ 0");
        }
    }
    if let Some(b) = args.blunder_um {
        if !(b.is_finite() && b > 0.0) {
            bail!("--blunder-um must be a finite number > 0");
        }
    }
    if args.strips == Some(0) || args.images_per_strip.is_some_and(|n| n < 2) {
        bail!("--strips must be ≥ 1 and --images-per-strip ≥ 2");
    }
    let camera = args.camera.map(|c| match c {
        Camera::RmkTop30 => CameraModel::RmkTop30,
        Camera::RmkTop15 => CameraModel::RmkTop15,
        Camera::DigitalFrame => CameraModel::DigitalFrame,
    });
    let flights = match command.scenario {
        Scenario::Paper => {
            if command.days == 0 {
                bail!("--days must be ≥ 1");
            }
            paper_days(&paper_options(args, camera)?, command.days, command.seed)
        }
        Scenario::Block => vec![block(&block_options(args, camera), command.seed)],
    };
    let flights = match geodetic_output(command)? {
        None => flights,
        Some(out) => flights
            .into_iter()
            .map(|mut f| {
                f.document = write_in_frame(&f.document, &out)
                    .map_err(|e| anyhow::anyhow!("cannot write in {}: {e}", out.crs))?;
                Ok(f)
            })
            .collect::<anyhow::Result<Vec<_>>>()?,
    };
    fs::create_dir_all(&command.out)
        .with_context(|| format!("cannot create {}", command.out.display()))?;
    for flight in &flights {
        write_flight(&command.out, flight)?;
    }
    tracing::info!(flights = flights.len(), out = %command.out.display(), "simulate.written");
    Ok(())
}

fn geodetic_output(command: &SimulateArgs) -> anyhow::Result<Option<GeodeticOutput>> {
    let Some(crs) = &command.crs else {
        if command.attitude.is_some() || command.geoid_undulation.is_some() {
            bail!("--attitude and --geoid-undulation need --crs");
        }
        return Ok(None);
    };
    let [lat, lon] = command.site[..] else {
        bail!("--site needs LAT,LON in degrees");
    };
    if !(lat.is_finite() && lon.is_finite() && lat.abs() < 89.0 && lon.abs() <= 180.0) {
        bail!("--site: latitude within ±89°, longitude within ±180°");
    }
    let projected = with_crs(crs, |c| c.kind() == CrsKind::Projected)
        .map_err(|e| anyhow::anyhow!("--crs: {e}"))?;
    let attitude = match command.attitude {
        Some(Attitude::OpkGrid) => AttitudeConvention::OpkGrid,
        Some(Attitude::OpkLocal) => AttitudeConvention::OpkLocal,
        Some(Attitude::Rph) => AttitudeConvention::Rph,
        None if projected => AttitudeConvention::OpkGrid,
        None => AttitudeConvention::OpkLocal,
    };
    Ok(Some(GeodeticOutput {
        crs: crs.clone(),
        site_lat_deg: lat,
        site_lon_deg: lon,
        attitude,
        geoid_undulation_m: command.geoid_undulation,
    }))
}

fn paper_options(args: &ScenarioArgs, camera: Option<CameraModel>) -> anyhow::Result<PaperOptions> {
    let mut o = PaperOptions::default();
    if let Some(c) = camera {
        o.camera = c;
    }
    if let Some(n) = args.strips {
        o.strips = (0..n)
            .map(|s| {
                if s % 2 == 0 {
                    StripDirection::East
                } else {
                    StripDirection::West
                }
            })
            .collect();
    }
    if let Some(d) = &args.directions {
        if d.is_empty() {
            bail!("--directions needs at least one of e, w, n, s");
        }
        o.strips = d
            .iter()
            .map(|d| match d {
                Direction::E => StripDirection::East,
                Direction::W => StripDirection::West,
                Direction::N => StripDirection::North,
                Direction::S => StripDirection::South,
            })
            .collect();
    }
    o.images_per_strip = args.images_per_strip.unwrap_or(o.images_per_strip);
    o.tie_points_per_image = args.tie_points.unwrap_or(o.tie_points_per_image);
    o.check_points = args.check_points.unwrap_or(o.check_points);
    o.blunders = args.blunders.unwrap_or(o.blunders);
    o.blunder_um = args.blunder_um.unwrap_or(o.blunder_um);
    o.noise_scale = args.noise_scale.map_or(o.noise_scale, NoiseScale::uniform);
    o.installation = args.installation.clone().unwrap_or(o.installation);
    if args.fixed_gnss_ins_noise {
        o.gnss_ins_noise = GnssInsNoise::Fixed {
            position_m: [0.1; 3],
            attitude_gon: [0.005; 3],
        };
    }
    o.kappa_jump = !args.no_kappa_jump;
    if let Some(d) = args.deformation_um {
        if !(d.is_finite() && d >= 0.0) {
            bail!("--deformation-um must be a finite number ≥ 0");
        }
        o.deformation_um = d;
    }
    let triple = |v: &Option<Vec<f64>>, name: &str| -> anyhow::Result<[f64; 3]> {
        match v {
            None => Ok([0.0; 3]),
            Some(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => Ok([v[0], v[1], v[2]]),
            Some(_) => bail!("{name} needs three finite numbers, e.g. 0,0,0.001"),
        }
    };
    o.position_drift_m_per_s = triple(&args.position_drift, "--position-drift")?;
    o.attitude_drift_gon_per_s = triple(&args.attitude_drift, "--attitude-drift")?;
    o.drift_group = match args.drift_group {
        DriftGroup::Block => GroupMode::Block,
        DriftGroup::Strip => GroupMode::Strip,
    };
    Ok(o)
}

fn block_options(args: &ScenarioArgs, camera: Option<CameraModel>) -> BlockOptions {
    let mut o = BlockOptions::default();
    o.camera = camera.unwrap_or(o.camera);
    o.strips = args.strips.unwrap_or(o.strips);
    o.images_per_strip = args.images_per_strip.unwrap_or(o.images_per_strip);
    o.tie_observations_per_image = args.tie_points.unwrap_or(o.tie_observations_per_image);
    o.check_points = args.check_points.unwrap_or(o.check_points);
    o.blunders = args.blunders.unwrap_or(o.blunders);
    o.blunder_um = args.blunder_um.unwrap_or(o.blunder_um);
    o.noise_scale = args.noise_scale.map_or(o.noise_scale, NoiseScale::uniform);
    o.installation = args.installation.clone().unwrap_or(o.installation);
    o
}

/// Validates the document as the service would (a bad `--installation` is refused here), then
/// writes it and its truth; small flights pretty-printed, big blocks compact.
fn write_flight(dir: &Path, flight: &SimulatedFlight) -> anyhow::Result<()> {
    let doc = &flight.document;
    validate_document(doc, &FlightDefaults::default())
        .map_err(|e| anyhow::anyhow!("simulated flight {} is not valid: {e}", doc.flight_id))?;
    let pretty = doc.observations.len() <= 20_000;
    write_json(
        &dir.join(format!("{}.flight.json", doc.flight_id)),
        doc,
        pretty,
    )?;
    write_json(
        &dir.join(format!("{}.truth.json", doc.flight_id)),
        &flight.truth,
        pretty,
    )
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T, pretty: bool) -> anyhow::Result<()> {
    let file =
        fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut out = BufWriter::new(file);
    let written = if pretty {
        serde_json::to_writer_pretty(&mut out, value)
    } else {
        serde_json::to_writer(&mut out, value)
    };
    written.with_context(|| format!("cannot write {}", path.display()))?;
    out.flush()
        .with_context(|| format!("cannot write {}", path.display()))
}
