//! The simulator's tracks through the decision filter: in a tower of alike
//! floors, vision knows the floor before a ride and cannot tell after it;
//! the barometer carries the floor belief along a lift ride, with the
//! datasheet's noise, drift and temperature offsets.
//!
//! Stairs are not here yet: with the filter's settling (a 4 s window within
//! 0.5 m), a stair climb with landings of 2 s or more, or slower than about
//! 0.17 m/s of height, settles mid-climb at half-storeys and the floor
//! belief ends split between two floors (measured with
//! `pressure::sim::Stairs`: 0 of 5 seeds right at 0.2 m/s with 2-3 s
//! landings, 5 of 5 without landings).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use roomsense::pressure::sim::{Ride, SensorModel, Walk, floor_heights, simulate};
use roomsense::pressure::{TrackCursor, height_between};
use roomsense::recognizer::filter::{DecisionFilter, DecisionOptions, Evidence, Hierarchy};

const FLOORS: [&str; 5] = ["floor1", "floor2", "floor3", "floor4", "floor5"];

fn tower() -> DecisionFilter {
    let labels: Vec<String> = FLOORS
        .iter()
        .flat_map(|f| [format!("{f}__hallway"), format!("{f}__kitchen")])
        .collect();
    let h = Hierarchy::from_labels(&labels).with_floor_heights(&floor_heights(&FLOORS));
    DecisionFilter::new(&DecisionOptions::default().validate().unwrap(), h)
}

/// Frames at 1 Hz: floor `from`'s hallway clearly until the first stay
/// ends, then every hallway alike. Samples up to each frame's time go
/// first (none without `barometer`).
fn run(walk: &Walk, from: usize, seed: u64, barometer: bool) -> Vec<f64> {
    let mut f = tower();
    let sim = simulate(walk, &SensorModel::default(), seed);
    let zero = sim.samples[0].hpa;
    let clear_until = walk.spans()[0].end;
    let mut track = TrackCursor::new(if barometer { sim.samples } else { Vec::new() });
    let mut t = 0.0;
    while t <= walk.end_time() {
        for s in track.due(t) {
            f.observe_height(s.t, height_between(zero, s.hpa));
        }
        let scores: Vec<f32> = (0..FLOORS.len() * 2)
            .map(|p| {
                let hallway = p % 2 == 0;
                if t < clear_until && p == 2 * from {
                    0.9
                } else if hallway {
                    0.5
                } else {
                    0.2
                }
            })
            .collect();
        f.update(t, Evidence::Scores(&scores));
        t += 1.0;
    }
    assert_eq!(f.follows_height(), barometer);
    f.floor_posterior().to_vec()
}

fn best(post: &[f64]) -> usize {
    post.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .unwrap()
        .0
}

fn check(ride: Ride, from: usize, to: usize) {
    let heights = floor_heights(&FLOORS);
    for seed in 0..5 {
        let walk = Walk::new(heights[FLOORS[from]])
            .stay(10.0)
            .ride(heights[FLOORS[to]], ride)
            .stay(30.0);
        let post = run(&walk, from, seed, true);
        assert_eq!(best(&post), to, "seed {seed}: {post:?}");
        assert!(post[to] > 0.9, "seed {seed}: {post:?}");
        // Vision alone still believes the floor it last told apart.
        let alone = run(&walk, from, seed, false);
        assert_eq!(best(&alone), from, "seed {seed}: {alone:?}");
    }
}

#[test]
fn a_simulated_lift_ride_moves_the_floor_belief_to_the_floor_reached() {
    check(Ride::lift(), 0, 3);
    check(Ride::lift(), 0, 1);
    check(Ride::lift(), 4, 2);
    // Lifts across the usual range of speeds and door times.
    for k in 0..5 {
        check(Ride::sample_lift(k), 1, 4);
    }
}

#[test]
fn a_simulated_stair_climb_with_landings_moves_the_floor_belief_too() {
    // Landings halfway up each storey settle for a moment; the filter waits
    // for a change that is a floor step.
    check(Ride::stairs(), 0, 2);
    check(Ride::stairs(), 3, 1);
    for k in 0..5 {
        check(Ride::sample_stairs(k), 1, 3);
    }
}
