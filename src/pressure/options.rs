//! The `[pressure]` section of the config: whether and how the daemon reads
//! a barometer.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::iio::{DEFAULT_SYSFS_ROOT, DeviceSelector};
use crate::capture::BackoffSpec;
use crate::options::InvalidValue;

/// Whether to use a barometer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Enabled {
    /// Use one if the board has it at start-up; without one, vision only
    /// (said once in the log).
    Auto,
    /// Always read it: a missing sensor is reported and retried with backoff.
    On,
    /// Never read one.
    Off,
}

/// The `[pressure]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PressureOptions {
    pub enabled: Enabled,
    /// IIO device: its `name` ("bmp280"), its folder (a path with `/`), or
    /// empty for the first device with a pressure channel.
    pub device: String,
    /// Readings per second.
    pub rate_hz: f64,
    /// Where the IIO devices are (tests point it at a fake tree).
    pub sysfs_root: PathBuf,
}

/// A few readings a second: the filter settles heights over 4 s
/// ([`crate::recognizer::filter::SETTLE_SECONDS`]) and a lift moves about
/// 2 m/s; faster only costs I2C traffic and power.
pub const DEFAULT_RATE_HZ: f64 = 4.0;
/// The BMP280's fastest output rate is 157 Hz; above 50 Hz is pointless here.
pub const MAX_RATE_HZ: f64 = 50.0;

impl Default for PressureOptions {
    fn default() -> Self {
        PressureOptions {
            enabled: Enabled::Auto,
            device: String::new(),
            rate_hz: DEFAULT_RATE_HZ,
            sysfs_root: PathBuf::from(DEFAULT_SYSFS_ROOT),
        }
    }
}

/// Validated [`PressureOptions`].
#[derive(Debug, Clone, PartialEq)]
pub struct PressureSpec {
    pub enabled: Enabled,
    pub device: DeviceSelector,
    /// Time between two readings.
    pub period: Duration,
    pub sysfs_root: PathBuf,
    /// Reopen pauses of a lost sensor (1 s doubling to 64 s, as the camera).
    pub backoff: BackoffSpec,
}

impl PressureOptions {
    pub fn validate(&self) -> Result<PressureSpec, InvalidValue> {
        let r = self.rate_hz;
        if !(r.is_finite() && r > 0.0 && r <= MAX_RATE_HZ) {
            return Err(InvalidValue::new(
                "rate_hz",
                format!("is {r}, must be in (0, {MAX_RATE_HZ}]"),
            ));
        }
        if self.sysfs_root.as_os_str().is_empty() {
            return Err(InvalidValue::new(
                "sysfs_root",
                format!("is empty, expected the IIO device folder ({DEFAULT_SYSFS_ROOT})"),
            ));
        }
        if self.device.trim() != self.device {
            return Err(InvalidValue::new(
                "device",
                format!("is {:?}: leading or trailing spaces", self.device),
            ));
        }
        Ok(PressureSpec {
            enabled: self.enabled,
            device: DeviceSelector::parse(&self.device),
            period: Duration::from_secs_f64(1.0 / r),
            sysfs_root: self.sysfs_root.clone(),
            backoff: BackoffSpec::default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_rates_do_not() {
        let spec = PressureOptions::default().validate().unwrap();
        assert_eq!(spec.enabled, Enabled::Auto);
        assert_eq!(spec.device, DeviceSelector::Any);
        assert_eq!(spec.period, Duration::from_millis(250));
        for r in [0.0, -1.0, 51.0, f64::NAN] {
            let o = PressureOptions {
                rate_hz: r,
                ..PressureOptions::default()
            };
            assert_eq!(o.validate().unwrap_err().key, "rate_hz");
        }
        let o = PressureOptions {
            device: " bmp280".into(),
            ..PressureOptions::default()
        };
        assert_eq!(o.validate().unwrap_err().key, "device");
    }
}
