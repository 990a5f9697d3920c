//! Dense SIFT per frame, keyed by resolution: roomsense's implementation
//! (group "roomsense") and, in the same run, VLFeat's C implementation from
//! Debian's libvl (group "vlfeat") when it loads, so the ratio can be read
//! off one report. Both at step 8, bin 4, flat window; both reuse their
//! buffers across iterations (our workspace, VLFeat's filter object).
//! Group "roomsense_default_scales": the three bin sizes the default
//! descriptor computes (4, 6, 8) in one call, as the daemon does, on the
//! same image as 8-bit grey.

// Bench code: a failed unwrap is the report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use roomsense::features::daemon_default;
use roomsense::features::dsift::{self, DenseDescriptors, DsiftOptions, DsiftWorkspace};

// The libloading binding to VLFeat, shared with tests/vlfeat_dsift.rs.
#[allow(dead_code)]
#[path = "../tests/common/vlfeat.rs"]
mod vlfeat;

use vlfeat::Vlfeat;

/// The processing size, half of it, and the camera's 640x360.
const SIZES: [(u32, u32); 3] = [(160, 90), (320, 180), (640, 360)];

/// A textured test image in [0, 1]: smooth structure plus seeded noise, so
/// both implementations do their full work (neither has a data-dependent
/// shortcut, but flat images would hide nothing either way).
fn test_image(w: u32, h: u32) -> Vec<f32> {
    let mut s = 0x5EED_u64;
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let n = (s >> 40) as f32 / (1u64 << 24) as f32;
            let smooth = 0.5 + 0.3 * ((x as f32 * 0.07).sin() * (y as f32 * 0.05).cos());
            (0.8 * smooth + 0.2 * n).clamp(0.0, 1.0)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let spec = DsiftOptions::default().validate().unwrap();
    let images: Vec<_> = SIZES
        .iter()
        .map(|&(w, h)| (w, h, test_image(w, h)))
        .collect();

    let mut group = c.benchmark_group("roomsense");
    for (w, h, img) in &images {
        let mut ws = DsiftWorkspace::new();
        let mut out = DenseDescriptors::new();
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("{w}x{h}")),
            img,
            |b, img| {
                b.iter(|| {
                    dsift::compute(&spec, black_box(img), *w, *h, &mut ws, &mut out);
                    black_box(out.values.len())
                })
            },
        );
    }
    group.finish();

    let scales: Vec<_> = daemon_default()
        .bins(spec.bin_size())
        .into_iter()
        .map(|bin_size| {
            DsiftOptions {
                step: spec.step(),
                bin_size,
            }
            .validate()
            .unwrap()
        })
        .collect();
    let mut group = c.benchmark_group("roomsense_default_scales");
    for (w, h, img) in &images {
        let gray = image::GrayImage::from_vec(
            *w,
            *h,
            img.iter().map(|&v| (v * 255.0).round() as u8).collect(),
        )
        .unwrap();
        let mut ws = DsiftWorkspace::new();
        let mut out = DenseDescriptors::new();
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("{w}x{h}")),
            &gray,
            |b, gray| {
                b.iter(|| {
                    let mut values = 0;
                    dsift::compute_gray_scales(&scales, black_box(gray), &mut ws, &mut out, |d| {
                        values += d.values.len();
                    });
                    black_box(values)
                })
            },
        );
    }
    group.finish();

    match Vlfeat::load() {
        Ok(lib) => {
            let mut group = c.benchmark_group("vlfeat");
            for (w, h, img) in &images {
                let mut filter = lib.dsift(*w, *h, spec.step(), spec.bin_size());
                group.bench_with_input(
                    BenchmarkId::from_parameter(format!("{w}x{h}")),
                    img,
                    |b, img| {
                        b.iter(|| {
                            filter.process(black_box(img));
                            black_box(filter.descriptors().len())
                        })
                    },
                );
            }
            group.finish();
        }
        Err(e) => eprintln!("group vlfeat not run: {e}"),
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
