//! A simulated barometer worn through a building: from a height-over-time
//! profile ([`Walk`]) to the pressure track a BMP280 would report
//! ([`simulate`]), for evaluating the floor-from-the-air fusion on recorded
//! clips that have no pressure.
//!
//! # What is modelled (and the sources)
//! - **Floors**: [`floor_level`] reads `floor10` as level 10 and
//!   `basement2` as level -2 (`basement0` is level 0); a level is
//!   [`STOREY_M`] = 3.6 m (a typical office storey, floor to floor, between
//!   the 3.0-4.0 m of residential and commercial towers). Heights are
//!   relative to level 0.
//! - **Air**: the ISA barometric formula ([`super::pressure_at_hpa`]) at
//!   `site_elevation_m` plus the height, scaled by the day's sea-level
//!   pressure.
//! - **Weather**: the sea-level pressure drifts linearly at a rate drawn per
//!   walk, uniform in ±`max_drift_hpa_per_hour` (1 hPa/h is a fast change;
//!   a passing front rarely exceeds it).
//! - **Sensor** (Bosch BMP280 datasheet, BST-BMP280-DS001): RMS noise per
//!   the datasheet's recommended settings (Table 7, "RMS noise" in cm, taken
//!   at 0.12 hPa/m: [`Bmp280Mode`]), output quantised to 0.0016 hPa (the
//!   20-bit resolution with the IIR filter on, Table 4 / key parameters),
//!   relative accuracy ±0.12 hPa (key parameters: the error of a pressure
//!   *difference* within 950-1050 hPa) as a smooth pressure-dependent error
//!   drawn per walk, and the temperature coefficient of offset, 1.5 Pa/K:
//!   at every ride's end the sensor sees a new temperature (normal,
//!   `temperature_step_sigma_k`) and follows it with a time constant
//!   `temperature_tau_seconds`, a small offset step. The IIR filter's lag
//!   (under a second at 7 Hz) is neglected: rides take tens of seconds.
//! - **Rides** ([`Ride`]): a lift waits `door_seconds` with its doors
//!   closing, accelerates at `accel_m_s2` (about 1 m/s², passenger comfort
//!   limits are 1-1.5), cruises at `cruise_m_s` (1.5-2.5 m/s in mid-rise
//!   towers) and brakes symmetrically, then waits `door_seconds` opening;
//!   stairs climb `vertical_m_s` (0.15-0.25 m/s of height, people on
//!   stairs) in flights of half a storey with a flat landing of
//!   `landing_seconds` between flights.
//!
//! Everything random is drawn from a ChaCha8 generator seeded by the
//! caller: the same walk, model and seed give the same track on every
//! machine.
//!
//! # Use
//! ```
//! use roomsense::pressure::sim::{Ride, SensorModel, Walk, floor_height_m, simulate};
//! // On floor 10 for a 30 s clip, then the lift to floor 14 and a 40 s clip there.
//! let walk = Walk::new(floor_height_m(10))
//!     .stay(30.0)
//!     .ride(floor_height_m(14), Ride::lift())
//!     .stay(40.0);
//! let sim = simulate(&walk, &SensorModel::default(), 7);
//! assert_eq!(sim.samples.len(), sim.truth.len());
//! // When the second clip starts (to put its frames on the same clock):
//! let second_clip_starts = walk.spans()[2].start;
//! assert!(second_clip_starts > 30.0);
//!
//! // The same with one visit per clip: (floor, seconds) in order.
//! let clips = [("floor10", 30.0), ("floor14", 40.0), ("floor14", 20.0), ("basement2", 25.0)];
//! let mut walk = Walk::new(0.0);
//! for (floor, seconds) in clips {
//!     let level = roomsense::pressure::sim::floor_level(floor).unwrap();
//!     walk = walk.visit(floor_height_m(level), seconds, Ride::lift());
//! }
//! let stays = walk.stays();
//! assert_eq!(stays.len(), clips.len());
//! assert_eq!(stays[2].start, stays[1].end); // same floor: no ride between
//! let sim = simulate(&walk, &SensorModel::default(), 1);
//! assert!(sim.samples.last().unwrap().t <= walk.end_time());
//! ```

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::{PressureSample, STANDARD_PRESSURE_HPA, pressure_at_hpa};

/// Height of one storey, floor to floor (m).
pub const STOREY_M: f64 = 3.6;
/// The datasheet's noise figures are in centimetres of height; hPa per metre
/// near sea level (the slope of [`super::pressure_at_hpa`]).
const HPA_PER_M: f64 = 0.12;

/// The level of a floor name: `floor10` -> 10, `basement2` -> -2, `ground`
/// -> 0; None for a name without a number.
pub fn floor_level(name: &str) -> Option<i32> {
    let lower = name.to_ascii_lowercase();
    if lower == "ground" {
        return Some(0);
    }
    let digits_at = lower.find(|c: char| c.is_ascii_digit())?;
    let number: i32 = lower[digits_at..].parse().ok()?;
    let word = &lower[..digits_at];
    match word {
        "basement" | "b" | "level-" => Some(-number),
        _ => Some(number),
    }
}

/// Height (m above level 0) of a level, [`STOREY_M`] per level.
pub fn floor_height_m(level: i32) -> f64 {
    f64::from(level) * STOREY_M
}

/// The assumed heights of every named floor that has a level (for
/// `Hierarchy::with_floor_heights` or a site's `floors.json`).
pub fn floor_heights<S: AsRef<str>>(floors: &[S]) -> BTreeMap<String, f64> {
    floors
        .iter()
        .filter_map(|f| floor_level(f.as_ref()).map(|l| (f.as_ref().to_owned(), floor_height_m(l))))
        .collect()
}

/// A lift ride's profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lift {
    /// Acceleration and braking (m/s²).
    pub accel_m_s2: f64,
    /// Top speed (m/s).
    pub cruise_m_s: f64,
    /// Doors closing before the car moves, and opening after it stops (s).
    pub door_seconds: f64,
}

impl Default for Lift {
    fn default() -> Self {
        Lift {
            accel_m_s2: 1.0,
            cruise_m_s: 2.0,
            door_seconds: 3.0,
        }
    }
}

/// A stair climb's profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stairs {
    /// Height gained (or lost) per second on a flight (m/s).
    pub vertical_m_s: f64,
    /// Storey height: a flight rises half of it.
    pub storey_m: f64,
    /// Time crossing a landing between two flights (s).
    pub landing_seconds: f64,
}

impl Default for Stairs {
    fn default() -> Self {
        Stairs {
            vertical_m_s: 0.2,
            storey_m: STOREY_M,
            landing_seconds: 3.0,
        }
    }
}

/// How a height change happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ride {
    Lift(Lift),
    Stairs(Stairs),
}

impl Ride {
    /// A lift with the default profile (1 m/s², 2 m/s, 3 s doors).
    pub fn lift() -> Ride {
        Ride::Lift(Lift::default())
    }

    /// Stairs with the default profile (0.2 m/s, 3.6 m storeys, 3 s landings).
    pub fn stairs() -> Ride {
        Ride::Stairs(Stairs::default())
    }

    /// A lift drawn from the usual range, deterministic for `seed`:
    /// acceleration 0.8-1.2 m/s², top speed 1.5-2.5 m/s, doors 2-5 s.
    pub fn sample_lift(seed: u64) -> Ride {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ride::Lift(Lift {
            accel_m_s2: rng.random_range(0.8..1.2),
            cruise_m_s: rng.random_range(1.5..2.5),
            door_seconds: rng.random_range(2.0..5.0),
        })
    }

    /// Stairs drawn from the usual range, deterministic for `seed`:
    /// 0.15-0.25 m/s of height, landings 1-3 s, [`STOREY_M`] storeys.
    pub fn sample_stairs(seed: u64) -> Ride {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ride::Stairs(Stairs {
            vertical_m_s: rng.random_range(0.15..0.25),
            storey_m: STOREY_M,
            landing_seconds: rng.random_range(1.0..3.0),
        })
    }

    /// Seconds the ride takes over `distance_m` (either way); 0 for no distance.
    pub fn duration(&self, distance_m: f64) -> f64 {
        let d = distance_m.abs();
        if d <= 0.0 {
            return 0.0;
        }
        match self {
            Ride::Lift(l) => 2.0 * l.door_seconds + lift_motion(l, d).total,
            Ride::Stairs(s) => {
                let (flights, rise) = stair_flights(s, d);
                flights as f64 * rise / s.vertical_m_s
                    + (flights.saturating_sub(1)) as f64 * s.landing_seconds
            }
        }
    }

    /// Metres covered (0..=distance) `tau` seconds into a ride over `distance_m` (> 0).
    fn covered(&self, distance_m: f64, tau: f64) -> f64 {
        let d = distance_m;
        match self {
            Ride::Lift(l) => {
                let m = lift_motion(l, d);
                let tau = (tau - l.door_seconds).clamp(0.0, m.total);
                let a = l.accel_m_s2;
                if tau < m.t_accel {
                    0.5 * a * tau * tau
                } else if tau < m.t_accel + m.t_cruise {
                    m.d_accel + m.v * (tau - m.t_accel)
                } else {
                    let left = m.total - tau;
                    d - 0.5 * a * left * left
                }
            }
            Ride::Stairs(s) => {
                let (flights, rise) = stair_flights(s, d);
                let flight_s = rise / s.vertical_m_s;
                let period = flight_s + s.landing_seconds;
                let k = ((tau / period).floor() as usize).min(flights - 1);
                let within = (tau - k as f64 * period).clamp(0.0, flight_s);
                (k as f64 * rise + within * s.vertical_m_s).min(d)
            }
        }
    }
}

/// A lift's trapezoidal (or, for short hops, triangular) velocity profile.
struct LiftMotion {
    t_accel: f64,
    t_cruise: f64,
    d_accel: f64,
    v: f64,
    total: f64,
}

fn lift_motion(l: &Lift, d: f64) -> LiftMotion {
    let a = l.accel_m_s2;
    let d_full = l.cruise_m_s * l.cruise_m_s / (2.0 * a);
    if d >= 2.0 * d_full {
        let t_accel = l.cruise_m_s / a;
        let t_cruise = (d - 2.0 * d_full) / l.cruise_m_s;
        LiftMotion {
            t_accel,
            t_cruise,
            d_accel: d_full,
            v: l.cruise_m_s,
            total: 2.0 * t_accel + t_cruise,
        }
    } else {
        let v = (d * a).sqrt();
        let t_accel = v / a;
        LiftMotion {
            t_accel,
            t_cruise: 0.0,
            d_accel: d / 2.0,
            v,
            total: 2.0 * t_accel,
        }
    }
}

/// (flights, rise per flight): flights of at most half a storey.
fn stair_flights(s: &Stairs, d: f64) -> (usize, f64) {
    let half = s.storey_m / 2.0;
    let flights = ((d / half) - 1e-9).ceil().max(1.0) as usize;
    (flights, d / flights as f64)
}

/// One part of a walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Leg {
    /// Stay at the current height for this long (s).
    Stay { seconds: f64 },
    /// Go to this height (m).
    Ride { to_m: f64, ride: Ride },
}

/// When a leg happens and where it goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// Seconds on the walk's clock.
    pub start: f64,
    pub end: f64,
    pub from_m: f64,
    pub to_m: f64,
    /// A ride (the height changes), not a stay.
    pub riding: bool,
}

/// A height-over-time profile: start somewhere, stay, ride, stay, ...
#[derive(Debug, Clone, PartialEq)]
pub struct Walk {
    start_t: f64,
    start_m: f64,
    legs: Vec<Leg>,
}

impl Walk {
    /// A walk starting at `height_m` at time 0.
    pub fn new(height_m: f64) -> Walk {
        Walk {
            start_t: 0.0,
            start_m: height_m,
            legs: Vec::new(),
        }
    }

    /// Start the walk's clock at `t0` seconds instead of 0 (samples and
    /// spans are on that clock).
    pub fn starting_at(mut self, t0: f64) -> Walk {
        self.start_t = t0;
        self
    }

    /// Stay at the current height for `seconds` (negative counts as 0).
    pub fn stay(mut self, seconds: f64) -> Walk {
        self.legs.push(Leg::Stay {
            seconds: seconds.max(0.0),
        });
        self
    }

    /// Ride to `height_m` (takes [`Ride::duration`] of the distance).
    pub fn ride(mut self, height_m: f64, ride: Ride) -> Walk {
        self.legs.push(Leg::Ride {
            to_m: height_m,
            ride,
        });
        self
    }

    /// Ride to `height_m` if not there already, then stay `seconds`: one
    /// clip on a floor.
    pub fn visit(self, height_m: f64, seconds: f64, ride: Ride) -> Walk {
        let here = self.end_height();
        let w = if (height_m - here).abs() > 0.0 {
            self.ride(height_m, ride)
        } else {
            self
        };
        w.stay(seconds)
    }

    pub fn legs(&self) -> &[Leg] {
        &self.legs
    }

    /// Every leg with its times and heights, in order.
    pub fn spans(&self) -> Vec<Span> {
        let mut t = self.start_t;
        let mut h = self.start_m;
        self.legs
            .iter()
            .map(|leg| {
                let span = match *leg {
                    Leg::Stay { seconds } => Span {
                        start: t,
                        end: t + seconds,
                        from_m: h,
                        to_m: h,
                        riding: false,
                    },
                    Leg::Ride { to_m, ride } => Span {
                        start: t,
                        end: t + ride.duration(to_m - h),
                        from_m: h,
                        to_m,
                        riding: true,
                    },
                };
                t = span.end;
                h = span.to_m;
                span
            })
            .collect()
    }

    /// The stays alone, in order: with one [`Walk::visit`] per clip, the
    /// i-th stay is when the i-th clip's frames are on the walk's clock.
    pub fn stays(&self) -> Vec<Span> {
        self.spans().into_iter().filter(|s| !s.riding).collect()
    }

    pub fn start_time(&self) -> f64 {
        self.start_t
    }

    /// When the last leg ends.
    pub fn end_time(&self) -> f64 {
        self.spans().last().map_or(self.start_t, |s| s.end)
    }

    fn end_height(&self) -> f64 {
        self.spans().last().map_or(self.start_m, |s| s.to_m)
    }

    /// The true height at `t` (the start height before the walk, the end
    /// height after it).
    pub fn height_at(&self, t: f64) -> f64 {
        height_in(&self.spans(), &self.legs, self.start_m, t)
    }
}

fn height_in(spans: &[Span], legs: &[Leg], start_m: f64, t: f64) -> f64 {
    let mut h = start_m;
    for (span, leg) in spans.iter().zip(legs) {
        if t < span.start {
            return h;
        }
        if t < span.end
            && let Leg::Ride { ride, .. } = leg
        {
            let d = span.to_m - span.from_m;
            return span.from_m + d.signum() * ride.covered(d.abs(), t - span.start);
        }
        h = span.to_m;
    }
    h
}

/// BMP280 settings from the datasheet's Table 7 (recommended use cases).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bmp280Mode {
    /// "Elevator / floor change detection": oversampling x4, IIR 4, 7.3 Hz,
    /// RMS noise 6.4 cm.
    ElevatorFloorChange,
    /// "Indoor navigation": x16, IIR 16, 26.3 Hz, 1.6 cm.
    IndoorNavigation,
    /// "Handheld device low-power": x16, IIR 4, 10 Hz, 4.0 cm.
    HandheldLowPower,
    /// "Handheld device dynamic": x4, IIR 16, 83.3 Hz, 2.4 cm.
    HandheldDynamic,
}

impl Bmp280Mode {
    /// RMS noise in metres of height (Table 7).
    pub fn noise_m(self) -> f64 {
        match self {
            Bmp280Mode::ElevatorFloorChange => 0.064,
            Bmp280Mode::IndoorNavigation => 0.016,
            Bmp280Mode::HandheldLowPower => 0.040,
            Bmp280Mode::HandheldDynamic => 0.024,
        }
    }
}

/// The simulated sensor and atmosphere.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    /// Samples per second delivered (the daemon reads a few Hz).
    pub rate_hz: f64,
    /// RMS noise of one reading (hPa).
    pub noise_hpa: f64,
    /// Output step (hPa): 0.0016 with the IIR filter on (20 bit).
    pub resolution_hpa: f64,
    /// Largest error of a pressure difference (hPa): ±0.12.
    pub relative_accuracy_hpa: f64,
    /// Weather: the drift rate is drawn uniform in ± this (hPa per hour).
    pub max_drift_hpa_per_hour: f64,
    /// Offset per kelvin of sensor temperature (hPa/K): 1.5 Pa/K.
    pub temperature_coefficient_hpa_per_k: f64,
    /// Standard deviation of the temperature change after a ride (K).
    pub temperature_step_sigma_k: f64,
    /// How fast the sensor takes the new temperature (s).
    pub temperature_tau_seconds: f64,
    /// Sea-level pressure at the walk's start (hPa).
    pub sea_level_hpa: f64,
    /// Height 0 of the walk above sea level (m).
    pub site_elevation_m: f64,
}

impl SensorModel {
    /// A BMP280 in `mode`, read at 4 Hz, in a building 50 m above sea level
    /// on a standard day.
    pub fn bmp280(mode: Bmp280Mode) -> SensorModel {
        SensorModel {
            rate_hz: 4.0,
            noise_hpa: mode.noise_m() * HPA_PER_M,
            resolution_hpa: 0.0016,
            relative_accuracy_hpa: 0.12,
            max_drift_hpa_per_hour: 1.0,
            temperature_coefficient_hpa_per_k: 0.015,
            temperature_step_sigma_k: 1.0,
            temperature_tau_seconds: 60.0,
            sea_level_hpa: STANDARD_PRESSURE_HPA,
            site_elevation_m: 50.0,
        }
    }

    /// A perfect sensor in still air (tests, and to see the rides alone).
    pub fn ideal() -> SensorModel {
        SensorModel {
            noise_hpa: 0.0,
            resolution_hpa: 0.0,
            relative_accuracy_hpa: 0.0,
            max_drift_hpa_per_hour: 0.0,
            temperature_coefficient_hpa_per_k: 0.0,
            ..SensorModel::default()
        }
    }
}

impl Default for SensorModel {
    /// [`Bmp280Mode::ElevatorFloorChange`], the datasheet's setting for this use.
    fn default() -> Self {
        SensorModel::bmp280(Bmp280Mode::ElevatorFloorChange)
    }
}

/// The true height at a sample's time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightSample {
    pub t: f64,
    pub height_m: f64,
}

/// A simulated track and what produced it.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulated {
    /// What the sensor reports, every `1 / rate_hz` s from the walk's start
    /// to its end (both included).
    pub samples: Vec<PressureSample>,
    /// The true height at each sample's time.
    pub truth: Vec<HeightSample>,
    /// The weather drift drawn for this walk (hPa per hour).
    pub drift_hpa_per_hour: f64,
}

/// The pressure track a sensor described by `sensor` reports along `walk`,
/// deterministic for `seed`.
pub fn simulate(walk: &Walk, sensor: &SensorModel, seed: u64) -> Simulated {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut uniform = |lo: f64, hi: f64| {
        if hi > lo {
            rng.random_range(lo..hi)
        } else {
            lo
        }
    };
    let drift = uniform(
        -sensor.max_drift_hpa_per_hour,
        sensor.max_drift_hpa_per_hour,
    );
    // Relative accuracy: error(p) = A sin(2π p / 100 hPa + φ), so that any
    // two pressures' difference is off by at most 2A <= the datasheet figure.
    let amplitude = uniform(0.0, sensor.relative_accuracy_hpa / 2.0);
    let phase = uniform(0.0, std::f64::consts::TAU);
    let spans = walk.spans();
    // The sensor's temperature deviation (K) after each ride: a random walk.
    let mut targets = Vec::new();
    let mut temperature = 0.0;
    for span in spans.iter().filter(|s| s.riding) {
        let z: f64 = StandardNormal.sample(&mut rng);
        temperature += sensor.temperature_step_sigma_k * z.clamp(-3.0, 3.0);
        targets.push((span.end, temperature));
    }
    let (t0, t1) = (walk.start_time(), walk.end_time());
    let step = 1.0 / sensor.rate_hz.max(1e-3);
    let n = ((t1 - t0) / step + 1e-9).floor() as usize + 1;
    let mut samples = Vec::with_capacity(n);
    let mut truth = Vec::with_capacity(n);
    for i in 0..n {
        let t = t0 + i as f64 * step;
        let h = height_in(&spans, walk.legs(), walk.start_m, t);
        let sea = sensor.sea_level_hpa + drift * (t - t0) / 3600.0;
        let air = pressure_at_hpa(sensor.site_elevation_m + h) * sea / STANDARD_PRESSURE_HPA;
        let accuracy = amplitude * (std::f64::consts::TAU * air / 100.0 + phase).sin();
        let kelvin = temperature_at(&targets, sensor.temperature_tau_seconds, t);
        let z: f64 = StandardNormal.sample(&mut rng);
        let mut hpa = air
            + accuracy
            + sensor.temperature_coefficient_hpa_per_k * kelvin
            + sensor.noise_hpa * z;
        if sensor.resolution_hpa > 0.0 {
            hpa = (hpa / sensor.resolution_hpa).round() * sensor.resolution_hpa;
        }
        samples.push(PressureSample { t, hpa });
        truth.push(HeightSample { t, height_m: h });
    }
    Simulated {
        samples,
        truth,
        drift_hpa_per_hour: drift,
    }
}

/// The sensor's temperature deviation at `t`: each step approached with
/// time constant `tau` from where the previous one had got to.
fn temperature_at(targets: &[(f64, f64)], tau: f64, t: f64) -> f64 {
    let approach = |from: f64, target: f64, dt: f64| {
        if tau > 0.0 {
            target + (from - target) * (-dt / tau).exp()
        } else {
            target
        }
    };
    // The deviation when the current step began, and that step.
    let mut start_value = 0.0;
    let mut current: Option<(f64, f64)> = None;
    for &(at, target) in targets {
        if t < at {
            break;
        }
        if let Some((prev_at, prev_target)) = current {
            start_value = approach(start_value, prev_target, at - prev_at);
        }
        current = Some((at, target));
    }
    current.map_or(0.0, |(at, target)| approach(start_value, target, t - at))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pressure::height_between;

    fn heights(sim: &Simulated) -> Vec<f64> {
        let p0 = sim.samples[0].hpa;
        sim.samples
            .iter()
            .map(|s| height_between(p0, s.hpa))
            .collect()
    }

    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }

    #[test]
    fn floors_are_levels_of_a_storey() {
        assert_eq!(floor_level("floor10"), Some(10));
        assert_eq!(floor_level("basement2"), Some(-2));
        assert_eq!(floor_level("basement0"), Some(0));
        assert_eq!(floor_level("ground"), Some(0));
        assert_eq!(floor_level("lobby"), None);
        assert!((floor_height_m(14) - floor_height_m(10) - 14.4).abs() < 1e-9);
        let h = floor_heights(&["floor3", "lobby", "basement2"]);
        assert_eq!(h.len(), 2);
        assert!((h["basement2"] + 7.2).abs() < 1e-9);
    }

    #[test]
    fn a_lift_ride_follows_its_profile() {
        let lift = Lift::default();
        // 14.4 m: 3 s doors, 2 s to 2 m/s (2 m), 5.2 s cruising, 2 s braking, 3 s doors.
        let d = Ride::Lift(lift).duration(14.4);
        assert!((d - (3.0 + 2.0 + 5.2 + 2.0 + 3.0)).abs() < 1e-9, "{d}");
        let walk = Walk::new(36.0)
            .stay(10.0)
            .ride(50.4, Ride::lift())
            .stay(10.0);
        assert_eq!(walk.height_at(12.0), 36.0); // doors closing
        assert!((walk.height_at(14.0) - 36.5).abs() < 1e-9); // 1 s at 1 m/s²
        assert!((walk.height_at(10.0 + 15.2 - 1.0) - 50.4).abs() < 1e-9); // doors opening
        let span = walk.spans()[1];
        assert!(span.riding && (span.end - 25.2).abs() < 1e-9);
        // Heights never overshoot and only climb.
        let mut last = 36.0;
        for i in 0..300 {
            let h = walk.height_at(f64::from(i) * 0.1);
            assert!(h >= last - 1e-12 && h <= 50.4 + 1e-12);
            last = h;
        }
        // A short hop never reaches cruise speed: triangular.
        let hop = Ride::lift().duration(2.0);
        assert!((hop - (6.0 + 2.0 * 2f64.sqrt())).abs() < 1e-9, "{hop}");
    }

    #[test]
    fn stairs_climb_in_half_storey_flights_with_landings() {
        // One storey down: two flights of 1.8 m at 0.2 m/s (9 s each), one landing.
        let stairs = Ride::stairs();
        assert!((stairs.duration(-3.6) - 21.0).abs() < 1e-9);
        let walk = Walk::new(3.6).ride(0.0, stairs);
        assert!((walk.height_at(9.0) - 1.8).abs() < 1e-9);
        assert!((walk.height_at(10.5) - 1.8).abs() < 1e-9); // on the landing
        assert!((walk.height_at(21.0) - 0.0).abs() < 1e-9);
        assert!((walk.height_at(4.5) - 2.7).abs() < 1e-9);
    }

    #[test]
    fn a_lift_ride_is_recovered_within_the_noise() {
        // Floor 10 for a minute, the lift to floor 14, a minute there.
        let walk = Walk::new(floor_height_m(10))
            .stay(60.0)
            .ride(floor_height_m(14), Ride::lift())
            .stay(60.0);
        for seed in 0..8 {
            let sim = simulate(&walk, &SensorModel::default(), seed);
            let h = heights(&sim);
            let spans = walk.spans();
            let before: Vec<f64> = h
                .iter()
                .zip(&sim.samples)
                .filter(|(_, s)| s.t < spans[0].end)
                .map(|(h, _)| *h)
                .collect();
            let after: Vec<f64> = h
                .iter()
                .zip(&sim.samples)
                .filter(|(_, s)| s.t > spans[1].end)
                .map(|(h, _)| *h)
                .collect();
            let change = mean(&after) - mean(&before);
            // 14.4 m, within the relative accuracy (±1 m) and the offset of a
            // temperature step (3 sigma: 0.045 hPa, 0.4 m).
            assert!((change - 14.4).abs() < 1.6, "seed {seed}: {change}");
            // And the stay is quiet: the datasheet noise (6.4 cm) plus the
            // quantisation, with weather drift over a minute (< 0.14 m).
            let sd = (before
                .iter()
                .map(|x| (x - mean(&before)).powi(2))
                .sum::<f64>()
                / before.len() as f64)
                .sqrt();
            assert!(sd < 0.15, "seed {seed}: {sd}");
        }
        // An ideal sensor gives the exact change, on the sample clock.
        let ideal = simulate(&walk, &SensorModel::ideal(), 0);
        let h = heights(&ideal);
        assert!((h[h.len() - 1] - 14.4).abs() < 1e-6, "{}", h[h.len() - 1]);
        assert_eq!(ideal.samples.len(), ideal.truth.len());
        assert!((ideal.samples[1].t - 0.25).abs() < 1e-12);
        assert!((ideal.samples.last().unwrap().t - walk.end_time()).abs() < 0.25);
    }

    #[test]
    fn weather_drift_stays_within_its_bound() {
        let walk = Walk::new(0.0).stay(3600.0);
        let mut rates = Vec::new();
        for seed in 0..20 {
            let sim = simulate(&walk, &SensorModel::default(), seed);
            assert!(sim.drift_hpa_per_hour.abs() <= 1.0);
            rates.push(sim.drift_hpa_per_hour);
            // Over the hour the pressure moved by the drift (and the
            // sensor's error, a hundredth of a hPa), not more.
            let first = mean(&sim.samples[..40].iter().map(|s| s.hpa).collect::<Vec<_>>());
            let n = sim.samples.len();
            let last = mean(
                &sim.samples[n - 40..]
                    .iter()
                    .map(|s| s.hpa)
                    .collect::<Vec<_>>(),
            );
            let moved = last - first;
            assert!(
                (moved - sim.drift_hpa_per_hour).abs() < 0.02,
                "seed {seed}: moved {moved}, drift {}",
                sim.drift_hpa_per_hour
            );
        }
        // Random per walk: both signs, not all alike.
        assert!(
            rates.iter().any(|r| *r > 0.1) && rates.iter().any(|r| *r < -0.1),
            "{rates:?}"
        );
    }

    #[test]
    fn a_seed_gives_the_same_track_and_another_seed_another() {
        let walk = Walk::new(0.0)
            .stay(20.0)
            .ride(7.2, Ride::stairs())
            .stay(20.0);
        let model = SensorModel::default();
        assert_eq!(simulate(&walk, &model, 3), simulate(&walk, &model, 3));
        assert_ne!(simulate(&walk, &model, 3), simulate(&walk, &model, 4));
    }

    #[test]
    fn sampled_rides_stay_in_their_ranges_and_repeat_for_a_seed() {
        let mut speeds = Vec::new();
        for seed in 0..50 {
            let Ride::Lift(l) = Ride::sample_lift(seed) else {
                panic!("not a lift")
            };
            assert!((0.8..1.2).contains(&l.accel_m_s2), "{l:?}");
            assert!((1.5..2.5).contains(&l.cruise_m_s), "{l:?}");
            assert!((2.0..5.0).contains(&l.door_seconds), "{l:?}");
            speeds.push(l.cruise_m_s);
            let Ride::Stairs(s) = Ride::sample_stairs(seed) else {
                panic!("not stairs")
            };
            assert!((0.15..0.25).contains(&s.vertical_m_s), "{s:?}");
            assert!((1.0..3.0).contains(&s.landing_seconds), "{s:?}");
        }
        assert_eq!(Ride::sample_lift(3), Ride::sample_lift(3));
        assert!(speeds.iter().any(|v| *v < 1.8) && speeds.iter().any(|v| *v > 2.2));
    }

    #[test]
    fn quantisation_is_the_datasheet_step() {
        let sim = simulate(&Walk::new(0.0).stay(10.0), &SensorModel::default(), 1);
        for s in &sim.samples {
            let steps = s.hpa / 0.0016;
            assert!((steps - steps.round()).abs() < 1e-6, "{}", s.hpa);
        }
    }

    #[test]
    fn temperature_steps_approach_their_target() {
        let targets = [(10.0, 2.0), (100.0, 1.0)];
        assert_eq!(temperature_at(&targets, 60.0, 5.0), 0.0);
        let at70 = temperature_at(&targets, 60.0, 70.0);
        assert!((at70 - 2.0 * (1.0 - (-1.0f64).exp())).abs() < 1e-9);
        assert!((temperature_at(&targets, 60.0, 10_000.0) - 1.0).abs() < 1e-6);
    }
}
