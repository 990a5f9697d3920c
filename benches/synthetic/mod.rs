//! What the benches share: a real frame (or a generated one) and a site of
//! random landmarks whose model has a descriptor's shapes. The model's
//! numbers (centroids, whitening) are random: a frame's cost depends on
//! their shapes, not their values, and training a real model would take
//! minutes.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use image::GrayImage;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roomsense::features::DEFAULT_PROCESSING_WIDTH;
use roomsense::features::cmd::{CmdBlock, CmdModel};
use roomsense::features::codebook::Codebook;
use roomsense::features::descriptor::{DescriptorSpec, Encoder};
use roomsense::features::dsift::{DESCRIPTOR_LEN, DsiftOptions};
use roomsense::features::quantised::QuantisedRows;
use roomsense::features::whiten::{Projection, Whitening};
use roomsense::frame::resize_to_width;
use roomsense::recognizer::landmarks::{Site, SiteModel};

// The shared-data lookup the tests use.
#[path = "../../tests/common/mod.rs"]
pub mod common;

pub fn frame_image(width: u32) -> (GrayImage, &'static str) {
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

/// `image` panned `dx` columns (wrapping): another picture of the same
/// cost. The recognizer skips a repeat of the picture before, so a bench
/// that showed it one picture again and again would time the skip.
pub fn panned(image: &GrayImage, dx: u32) -> GrayImage {
    let w = image.width();
    GrayImage::from_fn(w, image.height(), |x, y| *image.get_pixel((x + dx) % w, y))
}

fn random_unit(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    let v: Vec<f32> = (0..n).map(|_| rng.random::<f32>() - 0.5).collect();
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.into_iter().map(|x| x / norm).collect()
}

/// How a synthetic model holds its whitening.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    /// Int8 rows, as every model trained now.
    Int8,
    /// F32 rows, as models written before int8 (still read and applied).
    F32,
}

/// A site of `landmarks` random landmarks of `places` places (on 25
/// floors) with a model of `spec`'s shapes, in memory (save it to keep it).
pub fn site_for(spec: DescriptorSpec, dir: &Path, landmarks: usize, places: usize) -> Site {
    site_stored(spec, Storage::Int8, dir, landmarks, places)
}

/// [`site_for`], its whitening held as `storage` says.
pub fn site_stored(
    spec: DescriptorSpec,
    storage: Storage,
    dir: &Path,
    landmarks: usize,
    places: usize,
) -> Site {
    // A place's floor from the place alone: `i % 25` beside `i % places`
    // made a place of every pair (2043 of them for 102 asked).
    site_labelled(spec, storage, dir, landmarks, |i| {
        let place = i % places;
        format!("floor{}__place{place}", place % 25)
    })
}

/// A campus of `buildings` buildings of 25 floors each: `landmarks` random
/// landmarks of `places` places (`b<B>f<F>__place<P>`, a building's places
/// together), `buildings.toml` saying which floors each building holds,
/// and building 0 also holding the descriptors of every other frame in
/// `frames` (the wearer's building: the frames match it, as a walk matches
/// the building it was enrolled in). Saved.
pub fn campus_of_buildings(
    spec: DescriptorSpec,
    dir: &Path,
    landmarks: usize,
    places: usize,
    buildings: usize,
    frames: &Path,
) -> Site {
    let per_building = places.div_ceil(buildings);
    let label = |place: usize| {
        let b = place / per_building;
        format!("b{b}f{}__place{place}", place % 25)
    };
    let mut site = site_labelled(spec, Storage::Int8, dir, landmarks, |i| label(i % places));
    let scales = site.model.scales();
    let mut describer = roomsense::recognizer::describe::Describer::new(Default::default());
    let mut paths: Vec<PathBuf> = std::fs::read_dir(frames)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    paths.sort();
    for (i, p) in paths.iter().enumerate().step_by(2) {
        let gray = roomsense::capture::still::decode_gray_file(p).unwrap();
        let mut d = Vec::new();
        describer.describe(&site.model, &scales, &gray, &mut d);
        site.add(&label(i % per_building), None, format!("walk#{i}"), d)
            .unwrap();
    }
    site.save_landmarks().unwrap();
    let toml: String = (0..buildings)
        .map(|b| {
            let floors: Vec<String> = (0..25).map(|f| format!("\"b{b}f{f}\"")).collect();
            format!("b{b} = [{}]\n", floors.join(", "))
        })
        .collect();
    std::fs::write(dir.join("buildings.toml"), toml).unwrap();
    site
}

fn site_labelled(
    spec: DescriptorSpec,
    storage: Storage,
    dir: &Path,
    landmarks: usize,
    label: impl Fn(usize) -> String,
) -> Site {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let centroids: Vec<f32> = (0..spec.k)
        .flat_map(|_| random_unit(&mut rng, DESCRIPTOR_LEN))
        .collect();
    let codebook = Codebook::from_centroids(DESCRIPTOR_LEN, centroids).unwrap();
    let whitening = spec.whiten.map(|d| {
        let len = spec.raw_len(DESCRIPTOR_LEN);
        let projection: Vec<f32> = (0..d).flat_map(|_| random_unit(&mut rng, len)).collect();
        let projection = match storage {
            Storage::Int8 => Projection::Int8(QuantisedRows::<i8>::quantise(&projection, len)),
            Storage::F32 => Projection::F32(projection),
        };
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
    for i in 0..landmarks {
        let d = random_unit(&mut rng, dim);
        site.add(&label(i), None, format!("#{i}"), d).unwrap();
    }
    site
}

/// At most `count` frames to replay in `tmp/frames-<count>`, written at the
/// processing width (as the pipeline bench feeds them: the cost measured is
/// recognition, not shrinking a phone's frame): a benchmark place's
/// frames, or generated ones; and what they are.
pub fn replay_frames(tmp: &Path, count: usize) -> (PathBuf, String) {
    let dir = tmp.join(format!("frames-{count}"));
    std::fs::create_dir_all(&dir).unwrap();
    let place = common::find_data_dir()
        .map(|d| d.join("ie-tower/gallery/floor10__hallway"))
        .and_then(|d| std::fs::read_dir(d).ok());
    let Some(entries) = place else {
        let (image, _) = frame_image(DEFAULT_PROCESSING_WIDTH);
        let n = count.min(30);
        for i in 0..n {
            panned(&image, 3 * i as u32)
                .save(dir.join(format!("{i:03}.png")))
                .unwrap();
        }
        return (
            dir,
            format!("{n} generated frames (no benchmark data found)"),
        );
    };
    let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    paths.sort();
    paths.truncate(count);
    for (i, p) in paths.iter().enumerate() {
        let gray = roomsense::capture::still::decode_gray_file(p).unwrap();
        resize_to_width(&gray, DEFAULT_PROCESSING_WIDTH)
            .save(dir.join(format!("{i:03}.png")))
            .unwrap();
    }
    let what = format!(
        "{} frames of floor10__hallway at {DEFAULT_PROCESSING_WIDTH} px wide",
        paths.len()
    );
    (dir, what)
}

/// `replay --speed max --site <site> --frames <frames>`, the arguments of
/// the daemon's replay as the benches run it, appended to `command`.
pub fn replay_args<'c>(
    command: &'c mut std::process::Command,
    site: &Path,
    frames: &Path,
) -> &'c mut std::process::Command {
    command
        .args(["replay", "--speed", "max", "--site"])
        .arg(site)
        .arg("--frames")
        .arg(frames)
}
