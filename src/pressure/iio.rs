//! A Linux IIO barometer read through sysfs.
//!
//! The kernel's IIO drivers (bmp280, bme680, ms5611, lps22hb, dps310, ...)
//! expose each sensor as `/sys/bus/iio/devices/iio:deviceN/` with a `name`
//! file (the driver's chip name, e.g. `bmp280`) and a pressure channel,
//! either processed, `in_pressure_input`, or raw, `in_pressure_raw` with
//! `in_pressure_scale` (and optionally `in_pressure_offset`). Per the
//! kernel's IIO ABI (`Documentation/ABI/testing/sysfs-bus-iio`) pressure
//! "after application of scale and offset" is in **kilopascal**; a reading
//! is therefore multiplied by 10 to get hPa. Channel-indexed names
//! (`in_pressure0_input`, ...) are accepted too.
//!
//! A device is chosen by its `name` (the first match, by device folder
//! order), by its folder (a path), or, with [`DeviceSelector::Any`], as the
//! first device with a pressure channel. Every read error names the file.

use std::path::{Path, PathBuf};

use super::{PressureError, plausible_hpa};

/// The IIO device folder of a board.
pub const DEFAULT_SYSFS_ROOT: &str = "/sys/bus/iio/devices";
/// Hectopascal per kilopascal (the IIO ABI's pressure unit).
const HPA_PER_KPA: f64 = 10.0;

/// Which IIO device is the barometer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceSelector {
    /// The first device (in folder-name order) with a pressure channel.
    Any,
    /// The first device whose `name` file says this (e.g. "bmp280").
    Name(String),
    /// This device folder (e.g. `/sys/bus/iio/devices/iio:device0`).
    Path(PathBuf),
}

impl DeviceSelector {
    /// From a config value: empty = any, containing `/` = a path, else a name.
    pub fn parse(text: &str) -> DeviceSelector {
        let t = text.trim();
        if t.is_empty() {
            DeviceSelector::Any
        } else if t.contains('/') {
            DeviceSelector::Path(PathBuf::from(t))
        } else {
            DeviceSelector::Name(t.to_owned())
        }
    }

    fn describe(&self) -> String {
        match self {
            DeviceSelector::Any => "(any)".into(),
            DeviceSelector::Name(n) => format!("named {n:?}"),
            DeviceSelector::Path(p) => format!("at {}", p.display()),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Channel {
    Input(PathBuf),
    Raw {
        raw: PathBuf,
        scale: PathBuf,
        offset: Option<PathBuf>,
    },
}

/// An opened IIO pressure channel.
#[derive(Debug, Clone, PartialEq)]
pub struct IioPressure {
    dir: PathBuf,
    name: String,
    channel: Channel,
}

impl IioPressure {
    /// Find the barometer under `root` (normally [`DEFAULT_SYSFS_ROOT`]).
    pub fn find(root: &Path, selector: &DeviceSelector) -> Result<IioPressure, PressureError> {
        if let DeviceSelector::Path(dir) = selector {
            // A relative path is taken under the root (tests, containers).
            let dir = if dir.is_absolute() {
                dir.clone()
            } else {
                root.join(dir)
            };
            return IioPressure::open(&dir);
        }
        let entries = std::fs::read_dir(root).map_err(|source| PressureError::ListRoot {
            root: root.to_owned(),
            source,
        })?;
        let mut dirs: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        dirs.sort();
        let mut seen = Vec::new();
        for dir in dirs {
            let name = read_name(&dir);
            seen.push(format!(
                "{} ({})",
                dir.file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
                name.as_deref().unwrap_or("no name")
            ));
            let wanted = match selector {
                DeviceSelector::Name(n) => name.as_deref() == Some(n.as_str()),
                _ => true,
            };
            if !wanted {
                continue;
            }
            match IioPressure::open(&dir) {
                Ok(p) => return Ok(p),
                // A named device without a pressure channel is a real
                // problem; with Any, another device may have one.
                Err(e) if matches!(selector, DeviceSelector::Name(_)) => return Err(e),
                Err(_) => {}
            }
        }
        Err(PressureError::NotFound {
            root: root.to_owned(),
            wanted: selector.describe(),
            seen: if seen.is_empty() {
                "none".into()
            } else {
                seen.join(", ")
            },
        })
    }

    /// Open the pressure channel of the device folder `dir`.
    pub fn open(dir: &Path) -> Result<IioPressure, PressureError> {
        let name = read_name(dir).unwrap_or_else(|| "unnamed".into());
        for prefix in ["in_pressure", "in_pressure0"] {
            let input = dir.join(format!("{prefix}_input"));
            if input.exists() {
                return Ok(IioPressure {
                    dir: dir.to_owned(),
                    name,
                    channel: Channel::Input(input),
                });
            }
            let raw = dir.join(format!("{prefix}_raw"));
            let scale = dir.join(format!("{prefix}_scale"));
            if raw.exists() && scale.exists() {
                let offset = dir.join(format!("{prefix}_offset"));
                return Ok(IioPressure {
                    dir: dir.to_owned(),
                    name,
                    channel: Channel::Raw {
                        raw,
                        scale,
                        offset: offset.exists().then_some(offset),
                    },
                });
            }
        }
        Err(PressureError::NoChannel {
            dir: dir.to_owned(),
        })
    }

    /// The device's `name` (e.g. "bmp280").
    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// One reading, in hPa. Each call reads the sysfs files afresh (the
    /// driver triggers a conversion on read).
    pub fn read_hpa(&self) -> Result<f64, PressureError> {
        let (kpa, path) = match &self.channel {
            Channel::Input(p) => (read_number(p)?, p),
            Channel::Raw { raw, scale, offset } => {
                let r = read_number(raw)?;
                let s = read_number(scale)?;
                let o = match offset {
                    Some(p) => read_number(p)?,
                    None => 0.0,
                };
                ((r + o) * s, raw)
            }
        };
        let hpa = kpa * HPA_PER_KPA;
        if !plausible_hpa(hpa) {
            return Err(PressureError::Implausible {
                path: path.clone(),
                hpa,
            });
        }
        Ok(hpa)
    }
}

fn read_name(dir: &Path) -> Option<String> {
    std::fs::read_to_string(dir.join("name"))
        .ok()
        .map(|s| s.trim().to_owned())
}

fn read_number(path: &Path) -> Result<f64, PressureError> {
    let text = std::fs::read_to_string(path).map_err(|source| PressureError::Read {
        path: path.to_owned(),
        source,
    })?;
    let t = text.trim();
    t.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| PressureError::NotANumber {
            path: path.to_owned(),
            text: t.to_owned(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    /// A fake sysfs: `iio:device0` an accelerometer, `iio:device1` a
    /// bmp280 (processed channel), `iio:device2` a raw-channel barometer.
    fn tree() -> tempfile::TempDir {
        let root = tempfile::tempdir().unwrap();
        let d0 = root.path().join("iio:device0");
        fs::create_dir(&d0).unwrap();
        fs::write(d0.join("name"), "adxl345\n").unwrap();
        fs::write(d0.join("in_accel_x_raw"), "12\n").unwrap();
        let d1 = root.path().join("iio:device1");
        fs::create_dir(&d1).unwrap();
        fs::write(d1.join("name"), "bmp280\n").unwrap();
        fs::write(d1.join("in_pressure_input"), "101.325000000\n").unwrap();
        let d2 = root.path().join("iio:device2");
        fs::create_dir(&d2).unwrap();
        fs::write(d2.join("name"), "lps22hb\n").unwrap();
        // 4096 LSB per hPa: scale = 1 / 40960 kPa per LSB.
        fs::write(d2.join("in_pressure_raw"), "4096000\n").unwrap();
        fs::write(d2.join("in_pressure_scale"), "0.000024414\n").unwrap();
        root
    }

    #[test]
    fn found_by_name_and_read_in_kilopascal() {
        let root = tree();
        let p = IioPressure::find(root.path(), &DeviceSelector::Name("bmp280".into())).unwrap();
        assert_eq!(p.name(), "bmp280");
        assert!((p.read_hpa().unwrap() - 1013.25).abs() < 1e-9);
        // Any: the first device with a pressure channel, skipping the accelerometer.
        let any = IioPressure::find(root.path(), &DeviceSelector::Any).unwrap();
        assert_eq!(any.name(), "bmp280");
    }

    #[test]
    fn found_by_path_and_raw_times_scale() {
        let root = tree();
        let dir = root.path().join("iio:device2");
        let p = IioPressure::find(root.path(), &DeviceSelector::Path(dir.clone())).unwrap();
        assert_eq!(p.name(), "lps22hb");
        assert!((p.read_hpa().unwrap() - 999.997).abs() < 0.01);
        // With an offset file, (raw + offset) * scale.
        fs::write(dir.join("in_pressure_offset"), "4096\n").unwrap();
        let p = IioPressure::open(&dir).unwrap();
        assert!((p.read_hpa().unwrap() - 1000.997).abs() < 0.01);
        // A relative path is under the root.
        let rel = IioPressure::find(root.path(), &DeviceSelector::parse("./iio:device2")).unwrap();
        assert_eq!(rel.name(), "lps22hb");
    }

    #[test]
    fn missing_device_names_what_was_seen() {
        let root = tree();
        let err = IioPressure::find(root.path(), &DeviceSelector::Name("dps310".into()))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("dps310") && err.contains("adxl345") && err.contains("bmp280"),
            "{err}"
        );
        let err = IioPressure::find(&root.path().join("nope"), &DeviceSelector::Any)
            .unwrap_err()
            .to_string();
        assert!(err.contains("nope"), "{err}");
        let err = IioPressure::find(root.path(), &DeviceSelector::Name("adxl345".into()))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no pressure channel") && err.contains("iio:device0"),
            "{err}"
        );
    }

    #[test]
    fn unreadable_or_absurd_values_name_the_file() {
        let root = tree();
        let dir = root.path().join("iio:device1");
        let p = IioPressure::open(&dir).unwrap();
        fs::write(dir.join("in_pressure_input"), "busy\n").unwrap();
        let err = p.read_hpa().unwrap_err().to_string();
        assert!(
            err.contains("in_pressure_input") && err.contains("busy"),
            "{err}"
        );
        // hPa written where kPa belongs: 10 times too much.
        fs::write(dir.join("in_pressure_input"), "1013.25\n").unwrap();
        let err = p.read_hpa().unwrap_err().to_string();
        assert!(
            err.contains("in_pressure_input") && err.contains("10132.5"),
            "{err}"
        );
        fs::remove_file(dir.join("in_pressure_input")).unwrap();
        let err = p.read_hpa().unwrap_err().to_string();
        assert!(
            err.contains("cannot read") && err.contains("in_pressure_input"),
            "{err}"
        );
    }

    #[test]
    fn selectors_parse_from_config_text() {
        assert_eq!(DeviceSelector::parse(""), DeviceSelector::Any);
        assert_eq!(
            DeviceSelector::parse("bmp280"),
            DeviceSelector::Name("bmp280".into())
        );
        assert_eq!(
            DeviceSelector::parse("/sys/bus/iio/devices/iio:device0"),
            DeviceSelector::Path("/sys/bus/iio/devices/iio:device0".into())
        );
    }
}
