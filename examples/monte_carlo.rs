//! Monte Carlo of the seed paper's calibration day: bias and empirical STD / predicted σ of the
//! boresight angles and the vertical offset c0 over many seeds.
//!
//! `cargo run --release --example monte_carlo -- [SEEDS] [DAY]` (default 500 seeds, day 5).

use dgcal::adjust::adjust;
use dgcal::flight::validate_document;
use dgcal::simulate::{GnssInsNoise, PaperOptions, paper_days};
use rayon::prelude::*;

fn main() {
    let mut args = std::env::args().skip(1);
    let seeds: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(500);
    let day: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(5);
    let options = PaperOptions {
        gnss_ins_noise: GnssInsNoise::Fixed {
            position_m: [0.1; 3],
            attitude_gon: [0.005; 3],
        },
        ..Default::default()
    };
    let rows: Vec<([f64; 4], [f64; 4], f64)> = (0..seeds)
        .into_par_iter()
        .map(|seed| {
            let sim = paper_days(&options, day + 1, seed).pop().expect("one day");
            let flight = validate_document(&sim.document, &Default::default()).expect("valid");
            let r = adjust(&flight).expect("adjusts");
            let b = r.boresight.expect("boresight");
            let c0 = r.position_offsets[0].c0.clone().expect("c0");
            let c0_true = sim
                .truth
                .position_offsets
                .iter()
                .find(|g| g.group == "block")
                .map_or(0.0, |g| g.value[2]);
            (
                [
                    b.omega.value - sim.truth.boresight[0],
                    b.phi.value - sim.truth.boresight[1],
                    b.kappa.value - sim.truth.boresight[2],
                    c0.value - c0_true,
                ],
                [b.omega.sigma, b.phi.sigma, b.kappa.sigma, c0.sigma],
                r.sigma0,
            )
        })
        .collect();
    let n = rows.len() as f64;
    let mut out = String::new();
    out.push_str(&format!(
        "{} seeds, paper day {day}, Ebner 12 + block offsets, GNSS/INS noise = a priori\n",
        rows.len()
    ));
    out.push_str("parameter   bias          empirical STD  mean σ        ratio\n");
    for (k, name) in ["ω [gon]", "φ [gon]", "κ [gon]", "c0 [m]"]
        .iter()
        .enumerate()
    {
        let mean = rows.iter().map(|r| r.0[k]).sum::<f64>() / n;
        let std = (rows.iter().map(|r| (r.0[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let sigma = rows.iter().map(|r| r.1[k]).sum::<f64>() / n;
        out.push_str(&format!(
            "{name:<11} {mean:+.6e}  {std:.6e}   {sigma:.6e}  {:.3}\n",
            std / sigma
        ));
    }
    let s0 = rows.iter().map(|r| r.2).sum::<f64>() / n;
    out.push_str(&format!("mean σ0 {s0:.4}\n"));
    use std::io::Write;
    let _ = std::io::stdout().write_all(out.as_bytes());
}
