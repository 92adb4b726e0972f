//! Issue 8's target: a geodetic frame must not change the calibration flight's time by 5 % or
//! more. The paper block from its document (validation + whole product), in the local frame and
//! written in ETRS89 / UTM 32N with roll, pitch, heading, run in alternating rounds so that the
//! machine's drift (a shared VM's neighbours) falls on both alike; the figure is the median of
//! the per-round ratios, with its quartiles.
//!
//! `cargo bench --bench frame_overhead` (`DGCAL_BENCH_ROUNDS`, default 60, of 20 runs each).
//! Under `valgrind --tool=callgrind` the instruction counts of the two `run_*` functions give
//! the same comparison without wall-clock noise.

use std::hint::black_box;
use std::time::Instant;

use dgcal::adjust::adjust;
use dgcal::flight::{FlightDocument, validate_document};

mod common;
use common::{paper_document, paper_document_in_utm};

#[inline(never)]
fn run_local(doc: &FlightDocument) -> usize {
    let f = validate_document(black_box(doc), &Default::default()).expect("valid");
    adjust(&f).expect("adjusts").exposures.len()
}

#[inline(never)]
fn run_utm(doc: &FlightDocument) -> usize {
    let f = validate_document(black_box(doc), &Default::default()).expect("valid");
    adjust(&f).expect("adjusts").exposures.len()
}

fn time(runs: usize, f: impl Fn() -> usize) -> f64 {
    let start = Instant::now();
    for _ in 0..runs {
        black_box(f());
    }
    start.elapsed().as_secs_f64() / runs as f64
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is read from the command line.
    let rounds: usize = std::env::var("DGCAL_BENCH_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60);
    let runs = 20;
    let local = paper_document();
    let utm = paper_document_in_utm(&local);
    // Warm-up: PROJ's CRS built and cached, caches and allocator settled.
    time(runs, || run_local(&local));
    time(runs, || run_utm(&utm));
    let mut ratios = Vec::with_capacity(rounds);
    let (mut t_local, mut t_utm) = (Vec::new(), Vec::new());
    for round in 0..rounds {
        // Alternate which goes first.
        let (a, b) = if round % 2 == 0 {
            let a = time(runs, || run_local(&local));
            (a, time(runs, || run_utm(&utm)))
        } else {
            let b = time(runs, || run_utm(&utm));
            (time(runs, || run_local(&local)), b)
        };
        t_local.push(a);
        t_utm.push(b);
        ratios.push(b / a);
    }
    let q = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p).round() as usize]
    };
    eprintln!(
        "paper block from its document, {rounds} rounds of {runs}: local {:.3} ms, UTM 32N + RPH \
         {:.3} ms (medians); UTM/local = {:.3} (quartiles {:.3}–{:.3}); target < 1.05",
        q(&mut t_local, 0.5) * 1e3,
        q(&mut t_utm, 0.5) * 1e3,
        q(&mut ratios, 0.5),
        q(&mut ratios, 0.25),
        q(&mut ratios, 0.75),
    );
}
