//! One frame through the whole recognition, as the daemon's recognizer
//! thread runs it (quality gate, dense SIFT, descriptor, correlation with
//! every landmark, per-place scores, temporal decision), keyed by descriptor
//! and frame size, against a site the size of the benchmark building (2043
//! landmarks, 102 places). The paper's CMD and the daemon's default run side
//! by side so the ratio can be read off one report, and the default once
//! more with the f32 whitening of models written before int8. In the same
//! run, VLFeat's `vl_dsift` alone on the same frame (group
//! `vlfeat_dsift`, when Debian's libvl loads): at one bin size (the grid
//! of the dense-SIFT bench) and at the default's three, the dense SIFT the
//! daemon computes. Group `quantised_products`: the frame's two integer
//! products alone (the whitening's int8 projection, and the correlation
//! with every landmark at the building's size and a campus's), with the
//! portable `wide` kernel and the one this CPU is given (AVX2 where it has
//! it) side by side.
//!
//! Frames: real ones from `$ROOMSENSE_DATA/ie-tower` (default
//! `../shared/data`) when present, otherwise a generated texture (printed).
//! The model's numbers are random (`synthetic`): the cost of a frame
//! depends on their shapes, not their values. The site's memory is printed
//! too.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roomsense::features::descriptor::DescriptorSpec;
use roomsense::features::dsift::DsiftOptions;
use roomsense::features::quantised::{self, QuantisedRows, Value};
use roomsense::features::{DEFAULT_PROCESSING_WIDTH, daemon_default};
use roomsense::frame::Frame;
use roomsense::recognizer::filter::DecisionOptions;
use roomsense::recognizer::quality::QualitySpec;
use roomsense::recognizer::recognize::Recognizer;

const LANDMARKS: usize = 2043;
const PLACES: usize = 102;

mod synthetic;

use synthetic::common::vlfeat::Vlfeat;
use synthetic::{Storage, frame_image, site_stored};

fn bench(c: &mut Criterion) {
    let descriptors = [
        (
            "paper-cmd",
            DescriptorSpec::paper(roomsense::features::descriptor::DescriptorKind::Cmd),
            Storage::Int8,
        ),
        ("default", daemon_default(), Storage::Int8),
        // The same with the f32 whitening of models written before int8.
        ("default-f32-model", daemon_default(), Storage::F32),
    ];
    let mut group = c.benchmark_group("recognize_frame");
    group.measurement_time(Duration::from_secs(5));
    for width in [DEFAULT_PROCESSING_WIDTH, 480] {
        let (gray, what) = frame_image(width);
        for (name, spec, storage) in &descriptors {
            let tmp = tempfile::tempdir().unwrap();
            let site = site_stored(*spec, *storage, tmp.path(), LANDMARKS, PLACES);
            let model_bytes = site.model.encoder.codebook().centroids().len() * 4
                + site
                    .model
                    .encoder
                    .whitening()
                    .map_or(0, |w| w.projection().bytes() + w.mean().len() * 4);
            let landmark_bytes = site.gallery().bytes();
            eprintln!(
                "{name} ({spec}) at {}x{} ({what}): {} values per descriptor; model {:.1} MB, {LANDMARKS} landmarks {:.1} MB in the gallery",
                gray.width(),
                gray.height(),
                site.model.encoder.len(),
                model_bytes as f64 / 1e6,
                landmark_bytes as f64 / 1e6
            );
            let options = DecisionOptions::default().validate().unwrap();
            let mut recognizer = Recognizer::new(site, &options, QualitySpec::default());
            let mut seq = 0u64;
            // Two pictures in turn: a repeat of the one before is skipped.
            let pictures = [gray.clone(), synthetic::panned(&gray, 3)];
            group.bench_with_input(
                BenchmarkId::new(*name, format!("{}x{}", gray.width(), gray.height())),
                &pictures,
                |b, pictures| {
                    b.iter(|| {
                        seq += 1;
                        let frame = Frame {
                            seq,
                            captured_at: Duration::from_millis(seq * 66),
                            gray: pictures[(seq % 2) as usize].clone(),
                        };
                        black_box(recognizer.process(black_box(&frame)))
                    })
                },
            );
        }
    }
    group.finish();
    vlfeat_dsift(c);
    quantised_products(c);
}

/// `vl_dsift` alone on the frames above: one bin size, and the default's
/// three (flat window, step 8, as the daemon's).
fn vlfeat_dsift(c: &mut Criterion) {
    let lib = match Vlfeat::load() {
        Ok(lib) => lib,
        Err(e) => {
            eprintln!("group vlfeat_dsift not run: {e}");
            return;
        }
    };
    let base = DsiftOptions::default().validate().unwrap();
    let mut group = c.benchmark_group("vlfeat_dsift");
    group.measurement_time(Duration::from_secs(5));
    for width in [DEFAULT_PROCESSING_WIDTH, 480] {
        let (gray, _) = frame_image(width);
        let (w, h) = (gray.width(), gray.height());
        let image: Vec<f32> = gray.pixels().map(|p| f32::from(p.0[0]) / 255.0).collect();
        for (name, bins) in [
            ("one-scale", vec![base.bin_size()]),
            ("default-scales", daemon_default().bins(base.bin_size())),
        ] {
            let mut filters: Vec<_> = bins
                .iter()
                .map(|&bin| lib.dsift(w, h, base.step(), bin))
                .collect();
            group.bench_with_input(
                BenchmarkId::new(name, format!("{w}x{h}")),
                &image,
                |b, image| {
                    b.iter(|| {
                        for f in &mut filters {
                            f.process(black_box(image));
                            black_box(f.descriptors().len());
                        }
                    })
                },
            );
        }
    }
    group.finish();
}

/// Each row of `rows` dotted with `query` through `kernel`, summed (so
/// nothing is optimised away).
fn products<T: Value>(
    rows: &QuantisedRows<T>,
    query: &[i16],
    kernel: fn(&[T], &[i16]) -> i64,
) -> i64 {
    rows.values()
        .chunks_exact(rows.cols())
        .map(|r| kernel(r, query))
        .fold(0i64, i64::wrapping_add)
}

/// `rows x cols` random values in [-1, 1] quantised as `T`, and a random
/// query within `T::QUERY_MAX`.
fn random_rows<T: Value>(rows: usize, cols: usize, seed: u64) -> (QuantisedRows<T>, Vec<i16>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut next = move || rng.random::<f32>() * 2.0 - 1.0;
    let values: Vec<f32> = (0..rows * cols).map(|_| next()).collect();
    let query = (0..cols).map(|_| (next() * T::QUERY_MAX) as i16).collect();
    (QuantisedRows::quantise(&values, cols), query)
}

fn quantised_products(c: &mut Criterion) {
    let mut group = c.benchmark_group("quantised_products");
    group.measurement_time(Duration::from_secs(5));
    let dims = roomsense::features::DEFAULT_WHITENED_DIMS;
    let vlad = daemon_default().raw_len(128);
    let (projection, query) = random_rows::<i8>(dims, vlad, 1);
    for (kernel, f) in [
        ("portable", quantised::dot::<i8> as fn(&[i8], &[i16]) -> i64),
        ("this-cpu", i8::dot_kernel()),
    ] {
        group.bench_function(
            BenchmarkId::new(format!("whitening/{kernel}"), format!("{dims}x{vlad}")),
            |b| b.iter(|| products(black_box(&projection), &query, f)),
        );
    }
    drop(projection);
    for (site, landmarks) in [("building", LANDMARKS), ("campus", 100_000)] {
        let (gallery, query) = random_rows::<i16>(landmarks, dims, 2);
        for (kernel, f) in [
            (
                "portable",
                quantised::dot::<i16> as fn(&[i16], &[i16]) -> i64,
            ),
            ("this-cpu", i16::dot_kernel()),
        ] {
            group.bench_function(
                BenchmarkId::new(format!("{site}/{kernel}"), format!("{landmarks}x{dims}")),
                |b| b.iter(|| products(black_box(&gallery), &query, f)),
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
