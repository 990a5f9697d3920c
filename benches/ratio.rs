//! The whole recognition of a frame against VLFeat's `vl_dsift` alone, in
//! pairs: each pair runs one frame through the daemon's recognizer (quality
//! gate, dense SIFT at the default's bin sizes, descriptor, correlation with
//! a site the size of the benchmark building, decision) and `vl_dsift` at one
//! bin size on the same frame, back to back, in alternating order. A load
//! that comes and goes on a shared machine then slows both of a pair alike,
//! which criterion's separate groups, seconds apart, cannot promise (their
//! ratio swung from 0.7 to 1.2 in five rounds of one session). Prints
//!
//! ```text
//! ratio: <R> median of <N> pairs (p10 <A>, p90 <B>), recognition <X> ms, vl_dsift <Y> ms (medians)
//! ```
//!
//! `cargo bench --bench ratio` (about 20 s; needs Debian's libvl, else says
//! so and measures nothing). Frames as in the pipeline bench: real ones when
//! the benchmark data is found, else a generated texture.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::{Duration, Instant};

use roomsense::features::dsift::DsiftOptions;
use roomsense::features::{DEFAULT_PROCESSING_WIDTH, daemon_default};
use roomsense::frame::Frame;
use roomsense::recognizer::filter::DecisionOptions;
use roomsense::recognizer::quality::QualitySpec;
use roomsense::recognizer::recognize::Recognizer;

mod synthetic;

use synthetic::common::vlfeat::Vlfeat;
use synthetic::{Storage, frame_image, panned, site_stored};

/// Time spent warming up, then measuring.
const WARM_UP: Duration = Duration::from_secs(2);
const MEASURE: Duration = Duration::from_secs(15);

fn main() {
    let lib = match Vlfeat::load() {
        Ok(lib) => lib,
        Err(e) => {
            println!("ratio: not measured, {e}");
            return;
        }
    };
    let (gray, what) = frame_image(DEFAULT_PROCESSING_WIDTH);
    let (w, h) = gray.dimensions();
    let tmp = tempfile::tempdir().unwrap();
    let site = site_stored(daemon_default(), Storage::Int8, tmp.path(), 2043, 102);
    let options = DecisionOptions::default().validate().unwrap();
    let mut recognizer = Recognizer::new(site, &options, QualitySpec::default());
    // Two pictures in turn, as in the pipeline bench: a repeat is skipped.
    let pictures = [gray.clone(), panned(&gray, 3)];
    let scaled: Vec<Vec<f32>> = pictures
        .iter()
        .map(|g| g.pixels().map(|p| f32::from(p.0[0]) / 255.0).collect())
        .collect();
    let base = DsiftOptions::default().validate().unwrap();
    let mut vl = lib.dsift(w, h, base.step(), base.bin_size());
    println!("ratio: {w}x{h} frames ({what}), 2043 landmarks of 102 places, pairs for {MEASURE:?}");

    let mut seq = 0u64;
    let mut recognize = |i: usize| {
        seq += 1;
        let frame = Frame {
            seq,
            captured_at: Duration::from_millis(seq * 66),
            gray: pictures[i].clone(),
        };
        let t = Instant::now();
        black_box(recognizer.process(black_box(&frame)));
        t.elapsed().as_secs_f64()
    };
    let mut dsift = |i: usize| {
        let t = Instant::now();
        vl.process(black_box(&scaled[i]));
        black_box(vl.descriptors().len());
        t.elapsed().as_secs_f64()
    };

    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    let start = Instant::now();
    let mut n = 0usize;
    while start.elapsed() < WARM_UP + MEASURE {
        let i = n % 2;
        // Alternate which goes first, so neither always runs on a warm cache.
        let (a, b) = if (n / 2) % 2 == 0 {
            let a = recognize(i);
            (a, dsift(i))
        } else {
            let b = dsift(i);
            (recognize(i), b)
        };
        if start.elapsed() > WARM_UP {
            ours.push(a);
            theirs.push(b);
        }
        n += 1;
    }
    let mut ratios: Vec<f64> = ours.iter().zip(&theirs).map(|(a, b)| a / b).collect();
    println!(
        "ratio: {:.3} median of {} pairs (p10 {:.3}, p90 {:.3}), recognition {:.2} ms, vl_dsift {:.2} ms (medians)",
        quantile(&mut ratios, 0.5),
        ratios.len(),
        quantile(&mut ratios, 0.1),
        quantile(&mut ratios, 0.9),
        quantile(&mut ours, 0.5) * 1e3,
        quantile(&mut theirs, 0.5) * 1e3,
    );
}

/// The `q` quantile of `values` (nearest rank).
fn quantile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}
