//! Block-scenario tests: size, rays per tie point, formats, flying height, truth file.

use std::collections::HashMap;

use super::tests::{max_reprojection_error_mm, parses};
use super::*;

#[test]
fn default_block_is_large_and_well_formed() {
    let start = std::time::Instant::now();
    let f = block(&BlockOptions::default(), 7);
    let elapsed = start.elapsed();
    let doc = &f.document;
    assert_eq!(doc.exposures.len(), 1000);
    let per_image = doc.observations.len() as f64 / 1000.0;
    assert!((350.0..450.0).contains(&per_image), "{per_image}");
    let [hx, hy] = [33.7, 51.95];
    assert!(
        doc.observations
            .iter()
            .all(|o| o.xy_mm[0].abs() < hx && o.xy_mm[1].abs() < hy)
    );
    // Rays per tie point: 2 to 6 at 60 % / 30 % overlap.
    let mut rays: HashMap<&str, usize> = HashMap::new();
    for o in &doc.observations {
        *rays.entry(o.point.as_str()).or_default() += 1;
    }
    let max = rays.values().copied().max().unwrap();
    assert!(
        rays.values().all(|&r| r >= 1) && (4..=9).contains(&max),
        "{max}"
    );
    assert!(
        doc.ground_points.len() == 9
            && doc
                .ground_points
                .iter()
                .all(|g| rays.contains_key(g.id.as_str()))
    );
    // 100.5 mm at 1:16 667 (GSD 10 cm with 6 µm pixels): 1675 m above ground.
    let above = f.truth.exposures[0].position[2] - 300.0;
    assert!((above - 1675.0).abs() < 60.0, "{above}");
    assert!(elapsed.as_secs_f64() < 10.0, "{elapsed:?}");
    tracing::debug!(?elapsed, "block simulated");
}

#[test]
fn small_block_parses_and_reprojects() {
    let options = BlockOptions {
        strips: 3,
        images_per_strip: 8,
        tie_observations_per_image: 80,
        check_points: 2,
        blunders: 2,
        position_offset_m: [0.05, -0.03, 0.2],
        noise_scale: NoiseScale::uniform(0.0),
        ..Default::default()
    };
    let f = block(&options, 4);
    parses(&f.document);
    assert_eq!(f.truth.blunders.len(), 2);
    assert!(max_reprojection_error_mm(&f) < 1e-9);
    // The truth file reads back (to the last digit serde_json's float parser keeps).
    let json = serde_json::to_string(&f.truth).unwrap();
    let back: Truth = serde_json::from_str(&json).unwrap();
    assert_eq!(
        (back.points.len(), back.exposures.len()),
        (f.truth.points.len(), f.truth.exposures.len())
    );
    for (a, b) in back.exposures.iter().zip(&f.truth.exposures) {
        assert!(a.id == b.id && (0..3).all(|k| (a.position[k] - b.position[k]).abs() < 1e-6));
    }
}
