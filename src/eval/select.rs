//! Choosing a setting from a calibration grid, with room for the walks it
//! has not seen.
//!
//! Both calibrations (the decision's, [`super::sequence::calibrate`], and the
//! floor level's with a barometer, [`super::walks::calibrate`]) take the
//! settings whose worst row keeps the target precision. Taking the one with
//! the most coverage among them ([`Rule::Best`]) sits on the edge of what
//! the calibration walks allow: the loosest setting that none of them
//! happens to break. Held out, the walk that would have broken it is the one
//! left out, and it is replayed with the setting it would have refused.
//!
//! The one-standard-error rule ([`Rule::OneStandardError`]; Breiman et al.,
//! *Classification and Regression Trees*, 1984; Hastie, Tibshirani and
//! Friedman, *The Elements of Statistical Learning*, 7.10) allows for that:
//! coverage measured on a few dozen walks is known only to about its
//! standard error, so among the qualifying settings within one standard
//! error of the most coverage it takes the one that says least.
//!
//! Measured (README, "The floor from the air"): for the floor level, held
//! out over four codebooks, floors said right on second visits 93.1 % ->
//! 97.8 % (96.3 % over four seeds of the simulated sensor), for 5 points of
//! floor coverage; it is the floor level's rule. For the decision without a
//! barometer it gained nothing and, held out, named places on floors nobody
//! enrolled; that calibration keeps the most coverage.

use super::sequence::Rows;

/// Per kind of walk, the sums a coverage's standard error over clips needs:
/// coverage is a ratio of frames (covered over seen), so its error is the
/// ratio estimator's, `sqrt(n / (n - 1) · Σ (c_i - R f_i)²) / Σ f_i` with
/// `R = Σ c / Σ f`: a long clip weighs as its frames do.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Spread {
    clips: f64,
    covered: f64,
    frames: f64,
    covered_sq: f64,
    cross: f64,
    frames_sq: f64,
}

impl Spread {
    /// One clip (or walk part) that covered `covered` of its `frames`.
    pub fn of(covered: usize, frames: usize) -> Spread {
        let (c, f) = (covered as f64, frames as f64);
        Spread {
            clips: 1.0,
            covered: c,
            frames: f,
            covered_sq: c * c,
            cross: c * f,
            frames_sq: f * f,
        }
    }

    pub fn add(&mut self, o: &Spread) {
        self.clips += o.clips;
        self.covered += o.covered;
        self.frames += o.frames;
        self.covered_sq += o.covered_sq;
        self.cross += o.cross;
        self.frames_sq += o.frames_sq;
    }

    /// `self` without `o`, a part of it.
    pub fn without(&self, o: &Spread) -> Spread {
        Spread {
            clips: self.clips - o.clips,
            covered: self.covered - o.covered,
            frames: self.frames - o.frames,
            covered_sq: self.covered_sq - o.covered_sq,
            cross: self.cross - o.cross,
            frames_sq: self.frames_sq - o.frames_sq,
        }
    }

    /// The coverage's standard error (0 with fewer than two clips).
    pub fn standard_error(&self) -> f64 {
        if self.clips < 2.0 || self.frames <= 0.0 {
            return 0.0;
        }
        let r = self.covered / self.frames;
        let squares = self.covered_sq - 2.0 * r * self.cross + r * r * self.frames_sq;
        (squares.max(0.0) * self.clips / (self.clips - 1.0)).sqrt() / self.frames
    }
}

/// One grid point, as the choice reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// The lowest precision of any row: qualifies at the target.
    pub worst_precision: f64,
    /// What the calibration maximises, then what breaks its ties.
    pub coverage: f64,
    pub tie_coverage: f64,
    /// `coverage`'s standard error over the clips.
    pub standard_error: f64,
    /// How much it said: the announcements naming a place or a floor,
    /// then all that named something. The rule takes the least.
    pub said: (usize, usize),
}

/// How much the setting of `rows` said, as [`Candidate::said`] counts it.
pub fn said(rows: &Rows) -> (usize, usize) {
    rows.0.iter().fold((0, 0), |(named, all), c| {
        (
            named + c.place_announcements + c.floor_announcements,
            all + c.place_announcements + c.group_announcements,
        )
    })
}

/// How [`choose`] picks among the qualifying settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Rule {
    /// The most coverage.
    Best,
    /// The one-standard-error rule: the fewest places and floors said (then
    /// announcements) within one standard error of the most coverage.
    #[value(name = "one-se")]
    OneStandardError,
}

/// The index of the setting to take: by `rule` among those whose worst row
/// reaches `target`; if none does, the one with the best worst row. Ties go
/// to the lower index (the grid's order). `None` only for an empty grid.
pub fn choose(candidates: &[Candidate], target: f64, rule: Rule) -> Option<usize> {
    let by_coverage = |a: &Candidate, b: &Candidate| {
        a.coverage
            .total_cmp(&b.coverage)
            .then(a.tie_coverage.total_cmp(&b.tie_coverage))
    };
    let qualifying: Vec<usize> = (0..candidates.len())
        .filter(|&i| candidates[i].worst_precision >= target)
        .collect();
    let best = qualifying
        .iter()
        .copied()
        .max_by(|&a, &b| by_coverage(&candidates[a], &candidates[b]).then(b.cmp(&a)));
    let Some(best) = best else {
        return (0..candidates.len()).max_by(|&a, &b| {
            let (x, y) = (&candidates[a], &candidates[b]);
            x.worst_precision
                .total_cmp(&y.worst_precision)
                .then(by_coverage(x, y))
                .then(b.cmp(&a))
        });
    };
    match rule {
        Rule::Best => Some(best),
        Rule::OneStandardError => {
            let least = candidates[best].coverage - candidates[best].standard_error;
            qualifying
                .into_iter()
                .filter(|&i| candidates[i].coverage >= least)
                .min_by(|&a, &b| {
                    let (x, y) = (&candidates[a], &candidates[b]);
                    x.said.cmp(&y.said).then(by_coverage(y, x)).then(a.cmp(&b))
                })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(
        worst_precision: f64,
        coverage: f64,
        standard_error: f64,
        said: usize,
    ) -> Candidate {
        Candidate {
            worst_precision,
            coverage,
            tie_coverage: 0.0,
            standard_error,
            said: (said, 0),
        }
    }

    #[test]
    fn the_standard_error_is_the_ratio_estimators() {
        // Two clips of 10 frames, 2 and 6 covered: R = 0.4, residuals -2
        // and 2, so sqrt(2 / 1 · 8) / 20 = 0.2.
        let mut s = Spread::of(2, 10);
        s.add(&Spread::of(6, 10));
        assert!(
            (s.standard_error() - 0.2).abs() < 1e-12,
            "{}",
            s.standard_error()
        );
        // Equal coverage in every clip: no spread.
        let mut t = Spread::of(3, 10);
        t.add(&Spread::of(6, 20));
        assert!(t.standard_error().abs() < 1e-12);
        // A clip taken out again leaves what was there before.
        let mut u = s;
        u.add(&Spread::of(9, 30));
        assert_eq!(u.without(&Spread::of(9, 30)), s);
        assert_eq!(Spread::of(5, 9).standard_error(), 0.0);
    }

    #[test]
    fn the_best_rule_takes_the_most_coverage_that_qualifies() {
        let c = [
            candidate(0.99, 0.30, 0.05, 10),
            candidate(0.90, 0.60, 0.05, 20),
            candidate(0.96, 0.33, 0.05, 12),
        ];
        assert_eq!(choose(&c, 0.95, Rule::Best), Some(2));
    }

    #[test]
    fn one_standard_error_takes_the_most_cautious_within_it() {
        let c = [
            candidate(0.99, 0.30, 0.05, 10),
            candidate(0.90, 0.60, 0.05, 5),
            candidate(0.96, 0.33, 0.05, 12),
            candidate(1.00, 0.27, 0.05, 3),
        ];
        // Within 0.33 - 0.05 = 0.28: points 0 and 2 (3 is below, 1 does not
        // qualify); 0 says less.
        assert_eq!(choose(&c, 0.95, Rule::OneStandardError), Some(0));
        // With no spread it is the best rule.
        let sure: Vec<Candidate> = c
            .iter()
            .map(|x| Candidate {
                standard_error: 0.0,
                ..*x
            })
            .collect();
        assert_eq!(choose(&sure, 0.95, Rule::OneStandardError), Some(2));
    }

    #[test]
    fn with_nothing_qualifying_the_best_worst_row_is_taken() {
        let c = [candidate(0.80, 0.5, 0.1, 1), candidate(0.90, 0.1, 0.1, 9)];
        for rule in [Rule::Best, Rule::OneStandardError] {
            assert_eq!(choose(&c, 0.95, rule), Some(1));
        }
        assert_eq!(choose(&[], 0.95, Rule::Best), None);
    }
}
