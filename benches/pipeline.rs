//! One frame through the whole recognition, as the daemon's recognizer
//! thread runs it (quality gate, dense SIFT, descriptor, correlation with
//! every landmark, per-place scores, temporal decision), keyed by descriptor
//! and frame size, against a site the size of the benchmark building (2043
//! landmarks, 102 places). The paper's CMD and the daemon's default run side
//! by side so the ratio can be read off one report.
//!
//! Frames: real ones from `$ROOMSENSE_DATA/ie-tower` (default
//! `../shared/data`) when present, otherwise a generated texture (printed).
//! The model's numbers (centroids, whitening) are random: the cost of a frame
//! depends on their shapes, not their values, and training a real model here
//! would take minutes. The site's memory is printed too.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::GrayImage;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roomsense::features::cmd::{CmdBlock, CmdModel};
use roomsense::features::codebook::Codebook;
use roomsense::features::descriptor::{DescriptorSpec, Encoder};
use roomsense::features::dsift::{DESCRIPTOR_LEN, DsiftOptions};
use roomsense::features::whiten::Whitening;
use roomsense::features::{DEFAULT_PROCESSING_WIDTH, daemon_default};
use roomsense::frame::{Frame, resize_to_width};
use roomsense::recognizer::filter::DecisionOptions;
use roomsense::recognizer::landmarks::{Site, SiteModel};
use roomsense::recognizer::quality::QualitySpec;
use roomsense::recognizer::recognize::Recognizer;

const LANDMARKS: usize = 2043;
const PLACES: usize = 102;

// The shared-data lookup the tests use.
#[path = "../tests/common/mod.rs"]
mod common;

fn frame_image(width: u32) -> (GrayImage, &'static str) {
    let first = common::find_data_dir()
        .and_then(|root| std::fs::read_dir(root.join("ie-tower/gallery/floor10__hallway")).ok())
        .and_then(|mut d| d.find_map(|e| e.ok().map(|e| e.path())));
    if let Some(p) = first
        && let Ok(g) = roomsense::capture::still::decode_gray_file(&p)
    {
        return (resize_to_width(&g, width), "real ie-tower frame");
    }
    let h = width * 9 / 16;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let img = GrayImage::from_fn(width, h, |x, y| {
        let v = 128.0
            + 60.0 * ((x as f32 * 0.11).sin() * (y as f32 * 0.07).cos())
            + rng.random::<f32>() * 50.0;
        image::Luma([v.clamp(0.0, 255.0) as u8])
    });
    (img, "generated texture (no benchmark data found)")
}

fn random_unit(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    let v: Vec<f32> = (0..n).map(|_| rng.random::<f32>() - 0.5).collect();
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.into_iter().map(|x| x / norm).collect()
}

/// A site of `LANDMARKS` random landmarks with a model of `spec`'s shapes.
fn site_for(spec: DescriptorSpec, dir: &Path) -> Site {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let centroids: Vec<f32> = (0..spec.k)
        .flat_map(|_| random_unit(&mut rng, DESCRIPTOR_LEN))
        .collect();
    let codebook = Codebook::from_centroids(DESCRIPTOR_LEN, centroids).unwrap();
    let whitening = spec.whiten.map(|d| {
        let len = spec.raw_len(DESCRIPTOR_LEN);
        let projection: Vec<f32> = (0..d).flat_map(|_| random_unit(&mut rng, len)).collect();
        Whitening::from_parts(vec![0.0; len], projection, vec![1.0; d]).unwrap()
    });
    // CMD's learned reading: one symmetric block per sub-part (the parts
    // of `part_len` that `CmdModel` cuts K into, the last one shorter).
    let blocks = (0..spec.k)
        .step_by(spec.cmd.part_len)
        .map(|start| {
            let n = spec.cmd.part_len.min(spec.k - start);
            let whitening = (0..n * n)
                .map(|i| {
                    let (r, c) = (i / n, i % n);
                    if r == c {
                        1.0
                    } else {
                        0.01 * ((r + c) % 7) as f32
                    }
                })
                .collect();
            CmdBlock {
                mean: vec![0.0; n],
                whitening,
            }
        })
        .collect();
    let cmd = CmdModel::from_parts(spec.cmd, spec.k, blocks).unwrap();
    let encoder = Encoder::new(spec, codebook, cmd, whitening);
    let model = SiteModel {
        processing_width: DEFAULT_PROCESSING_WIDTH,
        dsift: DsiftOptions::default().validate().unwrap(),
        encoder,
    };
    let dim = model.encoder.len();
    let mut site = Site::create(dir, model, true).unwrap();
    for i in 0..LANDMARKS {
        let d = random_unit(&mut rng, dim);
        site.add(
            &format!("floor{}__place{}", i % 25, i % PLACES),
            None,
            format!("#{i}"),
            d,
        )
        .unwrap();
    }
    site
}

fn bench(c: &mut Criterion) {
    let descriptors = [
        (
            "paper-cmd",
            DescriptorSpec::paper(roomsense::features::descriptor::DescriptorKind::Cmd),
        ),
        ("default", daemon_default()),
    ];
    let mut group = c.benchmark_group("recognize_frame");
    group.measurement_time(Duration::from_secs(5));
    for width in [DEFAULT_PROCESSING_WIDTH, 480] {
        let (gray, what) = frame_image(width);
        for (name, spec) in &descriptors {
            let tmp = tempfile::tempdir().unwrap();
            let site = site_for(*spec, tmp.path());
            let model_bytes = site.model.encoder.codebook().centroids().len() * 4
                + site
                    .model
                    .encoder
                    .whitening()
                    .map_or(0, |w| w.projection().len() * 4 + w.mean().len() * 4);
            let landmark_bytes: usize = site.landmarks.iter().map(|l| l.descriptor.len() * 4).sum();
            eprintln!(
                "{name} ({spec}) at {}x{} ({what}): {} values per descriptor; model {:.1} MB, {LANDMARKS} landmarks {:.1} MB",
                gray.width(),
                gray.height(),
                site.model.encoder.len(),
                model_bytes as f64 / 1e6,
                landmark_bytes as f64 / 1e6
            );
            let options = DecisionOptions::default().validate().unwrap();
            let mut recognizer = Recognizer::new(site, &options, QualitySpec::default());
            let mut seq = 0u64;
            group.bench_with_input(
                BenchmarkId::new(*name, format!("{}x{}", gray.width(), gray.height())),
                &gray,
                |b, gray| {
                    b.iter(|| {
                        seq += 1;
                        let frame = Frame {
                            seq,
                            captured_at: Duration::from_millis(seq * 66),
                            gray: gray.clone(),
                        };
                        black_box(recognizer.process(black_box(&frame)))
                    })
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
