//! Air pressure: the floor from the air.
//!
//! In a tower whose floors repeat one layout a camera cannot tell floor 10's
//! hallway from floor 14's; a barometer can, because air pressure falls by
//! about 0.12 hPa per metre of height near sea level. This module turns
//! pressure into height and gets pressure from where it is:
//!
//! - [`iio`]: a Linux IIO barometer (BMP280 and the like) in sysfs;
//! - [`thread`]: the named reading thread ("pressure"), a few Hz, newest
//!   wins, a missing or failing sensor reported once and retried with backoff;
//! - [`track`]: the sidecar CSV (`t,hpa`) recorded beside a video or frames;
//! - [`sim`]: an honest simulated sensor (datasheet noise, quantisation,
//!   weather drift, temperature offsets, lift and stair rides) for the
//!   evaluation.
//!
//! The decision filter ([`crate::recognizer::filter`]) only sees heights in
//! metres relative to a zero that stays fixed while a sensor runs; the
//! conversion is [`height_between`].
//!
//! Invariants: only [`iio`] and [`track`] touch files; [`sim`] and the
//! conversions are pure and deterministic.

pub mod iio;
pub mod options;
pub mod sim;
pub mod thread;
pub mod track;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use iio::{DeviceSelector, IioPressure};
pub use options::{Enabled, PressureOptions, PressureSpec};
pub use thread::{PressureEvent, PressureSource, PressureThread, PressureThreadSpec};
pub use track::{TrackCursor, read_track, write_track};

/// One barometer reading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PressureSample {
    /// Seconds on the frames' clock (since the source started).
    pub t: f64,
    /// Pressure in hectopascal (millibar).
    pub hpa: f64,
}

/// ISA sea-level standard pressure (hPa), the reference of the barometric
/// formula. Only height *differences* are used, for which the reference
/// matters very little (a 30 hPa weather change alters a 36 m difference
/// by about 1 %).
pub const STANDARD_PRESSURE_HPA: f64 = 1013.25;
/// ISA sea-level temperature (K).
pub const STANDARD_TEMPERATURE_K: f64 = 288.15;
/// ISA temperature lapse rate in the troposphere (K/m).
pub const LAPSE_RATE_K_PER_M: f64 = 0.0065;
/// Exponent g·M / (R·L) of the barometric formula for the troposphere:
/// g = 9.80665 m/s², M = 0.0289644 kg/mol, R = 8.3144598 J/(mol·K),
/// L = [`LAPSE_RATE_K_PER_M`] (U.S. Standard Atmosphere 1976).
pub const BAROMETRIC_EXPONENT: f64 = 5.255_88;
/// Pressures a barometer on a person can read: the BMP280's range
/// (300-1100 hPa, +9000 to -500 m). Anything outside is a broken sensor or
/// a unit mistake (a kPa value read as hPa is 100 times too small).
pub const MIN_PLAUSIBLE_HPA: f64 = 300.0;
pub const MAX_PLAUSIBLE_HPA: f64 = 1100.0;

/// Height above the ISA sea-level reference (m) at pressure `hpa`, by the
/// barometric (hypsometric, constant lapse rate) formula
/// `h = T0/L · (1 - (p/p0)^(1/5.25588))`; near sea level the slope is
/// about 8.3 m per hPa (0.12 hPa per metre).
pub fn altitude_m(hpa: f64) -> f64 {
    STANDARD_TEMPERATURE_K / LAPSE_RATE_K_PER_M
        * (1.0 - (hpa / STANDARD_PRESSURE_HPA).powf(1.0 / BAROMETRIC_EXPONENT))
}

/// Pressure (hPa) at `height_m` above the ISA sea-level reference: the
/// inverse of [`altitude_m`].
pub fn pressure_at_hpa(height_m: f64) -> f64 {
    STANDARD_PRESSURE_HPA
        * (1.0 - LAPSE_RATE_K_PER_M * height_m / STANDARD_TEMPERATURE_K).powf(BAROMETRIC_EXPONENT)
}

/// Metres climbed from where the pressure was `reference_hpa` to where it is
/// `hpa` (negative: went down).
pub fn height_between(reference_hpa: f64, hpa: f64) -> f64 {
    altitude_m(hpa) - altitude_m(reference_hpa)
}

/// Whether `hpa` is a pressure a worn barometer can report.
pub fn plausible_hpa(hpa: f64) -> bool {
    hpa.is_finite() && (MIN_PLAUSIBLE_HPA..=MAX_PLAUSIBLE_HPA).contains(&hpa)
}

/// When the recording was on which floor: `[start, end)` seconds on the
/// pressure track's clock.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorSpan {
    pub floor: String,
    pub start: f64,
    pub end: f64,
}

/// One enrolment session's floor heights: per floor, the mean height of
/// the samples taken while on it, relative to the session's first sample
/// (metres; only differences between the floors mean anything). Floors
/// without a sample are left out.
pub fn session_floor_heights(
    samples: &[PressureSample],
    spans: &[FloorSpan],
) -> std::collections::BTreeMap<String, f64> {
    let mut sums: std::collections::BTreeMap<String, (f64, usize)> = Default::default();
    let Some(zero) = samples.first().map(|s| s.hpa) else {
        return Default::default();
    };
    for span in spans {
        for s in samples
            .iter()
            .filter(|s| s.t >= span.start && s.t < span.end)
        {
            let e = sums.entry(span.floor.clone()).or_default();
            e.0 += height_between(zero, s.hpa);
            e.1 += 1;
        }
    }
    sums.into_iter()
        .filter(|(_, (_, n))| *n > 0)
        .map(|(k, (sum, n))| (k, sum / n as f64))
        .collect()
}

/// Everything that can go wrong getting pressure.
#[derive(Debug, thiserror::Error)]
pub enum PressureError {
    #[error("cannot list IIO devices in {root}: {source}")]
    ListRoot {
        root: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("no IIO pressure sensor {wanted} under {root} (devices seen: {seen})")]
    NotFound {
        root: PathBuf,
        wanted: String,
        seen: String,
    },
    #[error(
        "{dir} has no pressure channel (neither in_pressure_input nor in_pressure_raw with in_pressure_scale)"
    )]
    NoChannel { dir: PathBuf },
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {text:?} is not a number")]
    NotANumber { path: PathBuf, text: String },
    #[error(
        "{path}: {hpa} hPa is no air pressure a worn sensor can read ({MIN_PLAUSIBLE_HPA}-{MAX_PLAUSIBLE_HPA} hPa)"
    )]
    Implausible { path: PathBuf, hpa: f64 },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}, line {line}: {problem}")]
    TrackLine {
        path: PathBuf,
        line: u64,
        problem: String,
    },
    #[error("{path}: {problem}")]
    Track { path: PathBuf, problem: String },
    #[error("cannot start the pressure thread: {0}")]
    Spawn(#[source] std::io::Error),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_metre_is_about_an_eighth_of_a_hectopascal_near_sea_level() {
        let per_m = STANDARD_PRESSURE_HPA - pressure_at_hpa(1.0);
        assert!((per_m - 0.12).abs() < 0.002, "{per_m}");
        // At 900 hPa (about 1000 m up) a metre is a little less.
        let h900 = altitude_m(900.0);
        assert!((h900 - 988.5).abs() < 1.0, "{h900}");
        let per_m_900 = 900.0 - pressure_at_hpa(h900 + 1.0);
        assert!((per_m_900 - 0.109).abs() < 0.002, "{per_m_900}");
    }

    #[test]
    fn altitude_and_pressure_are_inverse() {
        for h in [-400.0, 0.0, 36.0, 1234.5, 8000.0] {
            assert!((altitude_m(pressure_at_hpa(h)) - h).abs() < 1e-6, "{h}");
        }
        assert!((height_between(1000.0, 1000.0 - 1.2) - 10.0).abs() < 0.2);
        assert!(height_between(1000.0, 1001.0) < 0.0);
    }

    #[test]
    fn a_sessions_floors_are_the_mean_heights_while_on_them() {
        // 2 s on one floor, 2 s riding, 2 s one storey up (3.6 m).
        let samples: Vec<PressureSample> = (0..24)
            .map(|i| {
                let t = f64::from(i) * 0.25;
                let h = if t < 2.0 {
                    0.0
                } else if t < 4.0 {
                    1.8 * (t - 2.0)
                } else {
                    3.6
                };
                PressureSample {
                    t,
                    hpa: pressure_at_hpa(h),
                }
            })
            .collect();
        let spans = [
            FloorSpan {
                floor: "floor1".into(),
                start: 0.0,
                end: 2.0,
            },
            FloorSpan {
                floor: "floor2".into(),
                start: 4.0,
                end: 6.0,
            },
            FloorSpan {
                floor: "floor3".into(),
                start: 7.0,
                end: 9.0,
            },
        ];
        let h = session_floor_heights(&samples, &spans);
        assert_eq!(h.len(), 2, "{h:?}");
        assert!(h["floor1"].abs() < 1e-6);
        assert!((h["floor2"] - 3.6).abs() < 1e-6);
    }

    #[test]
    fn implausible_pressures_are_refused() {
        assert!(plausible_hpa(1013.0));
        assert!(!plausible_hpa(101.3)); // kPa read as hPa
        assert!(!plausible_hpa(f64::NAN));
        assert!(!plausible_hpa(5000.0));
    }
}
