//! `check-config FILE`: parse and validate, say what is wrong and where.

use crate::cli::CheckConfigArgs;

pub fn run(args: &CheckConfigArgs) -> anyhow::Result<()> {
    let config = roomsense::config::load(&args.file)?;
    outln!(
        "{}: ok (site {}, camera {}, speech backend {}, voice {})",
        args.file.display(),
        config.site.display(),
        config.capture.camera.device.display(),
        config.speech.backend,
        config.speech.voice.voice
    );
    Ok(())
}
