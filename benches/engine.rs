//! Engine benchmarks (issue 2, "Performance"):
//! - the seed paper's calibration block (14 images, 21 GCPs, Ebner 12), whole product with data
//!   snooping, the control-only adjustment and the forward intersections;
//! - a 1000-image block (10 strips × 100, digital frame camera, ~400 tie observations per image,
//!   GNSS/INS priors, one boresight) to convergence.
//!
//! `cargo bench --bench engine` (criterion, one thread).

use std::sync::OnceLock;

use criterion::{Criterion, criterion_group, criterion_main};
use dgcal::adjust::adjust;
use dgcal::flight::{Flight, validate_document};
use dgcal::simulate::{BlockOptions, block};

mod common;
use common::{paper_document, paper_document_in_utm};

fn paper_flight() -> Flight {
    validate_document(&paper_document(), &Default::default()).unwrap()
}

fn paper_block(c: &mut Criterion) {
    let flight = paper_flight();
    adjust(&flight).expect("paper block adjusts");
    c.bench_function("paper_block_whole_product", |b| {
        b.iter(|| adjust(std::hint::black_box(&flight)).unwrap())
    });
}

/// The paper block from its document, validation included: in the local frame, and written in
/// ETRS89 / UTM 32N with roll, pitch, heading (the frame's whole cost: PROJ conversions into
/// L at validation, back into the CRS for the result).
fn paper_block_frames(c: &mut Criterion) {
    let local = paper_document();
    let utm = paper_document_in_utm(&local);
    for (name, doc) in [
        ("paper_block_document_local", local),
        ("paper_block_document_utm_rph", utm),
    ] {
        c.bench_function(name, |b| {
            b.iter(|| {
                let f = validate_document(std::hint::black_box(&doc), &Default::default()).unwrap();
                adjust(&f).unwrap()
            })
        });
    }
}

fn large_block(c: &mut Criterion) {
    // Built on first use only, so that `--bench paper_block` neither waits for nor profiles the
    // simulation of 388 000 observations.
    static FLIGHT: OnceLock<Flight> = OnceLock::new();
    let mut group = c.benchmark_group("block_1000_images");
    group.sample_size(10);
    group.bench_function("to_convergence", |b| {
        let flight = FLIGHT.get_or_init(|| {
            let sim = block(&BlockOptions::default(), 7);
            validate_document(&sim.document, &Default::default()).unwrap()
        });
        b.iter(|| dgcal::adjust::solve_only(std::hint::black_box(flight)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, paper_block, paper_block_frames, large_block);
criterion_main!(benches);
