//! `roomsense dsift`: dense SIFT of images to float32 .npy files.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use roomsense::capture::still::decode_gray_file;
use roomsense::eval::npy;
use roomsense::features::dsift::{
    DESCRIPTOR_LEN, DenseDescriptors, DsiftOptions, DsiftWorkspace, compute_gray,
};
use roomsense::frame::resize_to_width;

use crate::cli::DsiftArgs;

/// Columns per row: keypoint x, y, then the descriptor.
const COLUMNS: usize = 2 + DESCRIPTOR_LEN;

pub fn run(args: &DsiftArgs) -> anyhow::Result<()> {
    let spec = DsiftOptions {
        step: args.step,
        bin_size: args.bin,
    }
    .validate()
    .map_err(|e| {
        let flag = if e.key == "bin_size" {
            "bin"
        } else {
            e.key.as_str()
        };
        anyhow::anyhow!("--{flag} {}", e.problem)
    })?;
    if args.out.is_some() && args.images.len() > 1 {
        bail!(
            "--out takes one image; use --out-dir for {} images",
            args.images.len()
        );
    }
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut ws = DsiftWorkspace::default();
    let mut dense = DenseDescriptors::default();
    for image in &args.images {
        let gray = decode_gray_file(image)?;
        let gray = if args.no_resize {
            gray
        } else {
            resize_to_width(&gray, args.width)
        };
        let t = Instant::now();
        for _ in 0..args.repeat {
            compute_gray(&spec, &gray, &mut ws, &mut dense);
        }
        let per = t.elapsed().as_secs_f64() / args.repeat as f64;
        let mut rows = Vec::with_capacity(dense.len() * COLUMNS);
        for i in 0..dense.len() {
            rows.extend_from_slice(&dense.keypoints[i]);
            rows.extend_from_slice(dense.descriptor(i));
        }
        let out = output_path(args, image);
        npy::write_f32(&out, dense.len(), COLUMNS, &rows)?;
        outln!(
            "{}: {}x{} -> {} keypoints, {:.3} ms per computation ({} repeats) -> {}",
            image.display(),
            gray.width(),
            gray.height(),
            dense.len(),
            per * 1e3,
            args.repeat,
            out.display()
        );
    }
    Ok(())
}

fn output_path(args: &DsiftArgs, image: &std::path::Path) -> PathBuf {
    match (&args.out, &args.out_dir) {
        (Some(out), _) => out.clone(),
        (None, Some(dir)) => {
            let stem = image
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "image".into());
            dir.join(format!("{stem}.npy"))
        }
        (None, None) => PathBuf::from("dsift.npy"),
    }
}
