//! Helpers shared by the integration tests.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use roomsense::features::codebook::Codebook;
use roomsense::features::descriptor::{DescriptorKind, Encoder};
use roomsense::features::dsift::DsiftOptions;
use roomsense::recognizer::landmarks::{Site, SiteModel};

/// A small untrained MDT model: for tests of the store and the commands,
/// not of recognition.
pub fn tiny_model() -> SiteModel {
    let centroids = (0..128 * 4).map(|i| (i % 7) as f32 / 7.0).collect();
    let codebook = Codebook::from_centroids(128, centroids).unwrap();
    SiteModel {
        processing_width: 160,
        dsift: DsiftOptions::default().validate().unwrap(),
        encoder: Encoder::untrained(DescriptorKind::Mdt, codebook),
    }
}

/// A site at `dir` with places a (landmarks a1, a2) and b (b1, b2).
pub fn tiny_site(dir: &Path) -> Site {
    let mut site = Site::create(dir, tiny_model(), true).unwrap();
    let len = site.model.encoder.len();
    for (place, source) in [("a", "a1"), ("a", "a2"), ("b", "b1"), ("b", "b2")] {
        site.add(place, None, source.into(), vec![0.25; len])
            .unwrap();
    }
    site.save_landmarks().unwrap();
    site
}
