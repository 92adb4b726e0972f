//! The 1000-image block of issue 2 (10 strips × 100 images, digital frame camera, ~400 tie
//! observations per image, GNSS/INS priors, one boresight): times simulation, the adjustment to
//! convergence and the whole product, and prints peak memory.
//!
//! `cargo run --release --example block_1000 -- [STRIPS] [IMAGES_PER_STRIP]`

use std::time::Instant;

use dgcal::adjust::{adjust, solve_only};
use dgcal::flight::validate_document;
use dgcal::simulate::{BlockOptions, block};

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let strips = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    let images = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let t = Instant::now();
    let sim = block(
        &BlockOptions {
            strips,
            images_per_strip: images,
            ..Default::default()
        },
        7,
    );
    let flight = validate_document(&sim.document, &Default::default()).expect("valid");
    let t_sim = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let s = solve_only(&flight).expect("converges");
    let t_solve = t.elapsed().as_secs_f64();
    let mem_solve = peak_rss_mb();
    let t = Instant::now();
    let r = adjust(&flight).expect("adjusts");
    let t_all = t.elapsed().as_secs_f64();
    let b = r.boresight.expect("boresight");
    let out = format!(
        "{} exposures, {} image observations, {} unknowns\n\
         simulate+validate {t_sim:.2} s; to convergence {t_solve:.2} s ({} iterations, σ0 {:.4}); whole product {t_all:.2} s\n\
         peak RSS after solve {mem_solve:.0} MB, after whole product {:.0} MB\n\
         boresight error (gon): {:+.5} {:+.5} {:+.5} (σ {:.5} {:.5} {:.5})\n",
        flight.exposures.len(),
        flight.observations.len(),
        s.unknowns,
        s.iterations,
        s.sigma0,
        peak_rss_mb(),
        b.omega.value - sim.truth.boresight[0],
        b.phi.value - sim.truth.boresight[1],
        b.kappa.value - sim.truth.boresight[2],
        b.omega.sigma,
        b.phi.sigma,
        b.kappa.sigma,
    );
    use std::io::Write;
    let _ = std::io::stdout().write_all(out.as_bytes());
}
