//! Scores of a classifier on labelled queries: accuracy, the paper's
//! precision at N (Eq. 8), per-class accuracy and the confusion matrix.

use crate::recognizer::matcher::Match;

/// Precision at N (Eq. 8) for one query: the fraction of the `n` best
/// retrieved gallery frames whose class is the query's. Fewer than `n`
/// gallery frames count the missing ones as wrong, as Eq. 8 divides by N.
pub fn precision_at(ranked: &[Match], truth: u32, n: usize) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let hits = ranked.iter().take(n).filter(|m| m.class == truth).count();
    hits as f64 / n as f64
}

/// Counts of (true class, predicted class).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Confusion {
    n: usize,
    counts: Vec<u32>,
}

impl Confusion {
    pub fn new(n_classes: usize) -> Confusion {
        Confusion {
            n: n_classes,
            counts: vec![0; n_classes * n_classes],
        }
    }

    pub fn add(&mut self, truth: u32, predicted: u32) {
        self.counts[truth as usize * self.n + predicted as usize] += 1;
    }

    pub fn classes(&self) -> usize {
        self.n
    }

    pub fn get(&self, truth: usize, predicted: usize) -> u32 {
        self.counts[truth * self.n + predicted]
    }

    pub fn total(&self) -> u32 {
        self.counts.iter().sum()
    }

    pub fn correct(&self) -> u32 {
        (0..self.n).map(|i| self.get(i, i)).sum()
    }

    /// Fraction of queries classified right.
    pub fn accuracy(&self) -> f64 {
        let t = self.total();
        if t == 0 {
            0.0
        } else {
            f64::from(self.correct()) / f64::from(t)
        }
    }

    /// Queries of class `c`.
    pub fn support(&self, c: usize) -> u32 {
        (0..self.n).map(|p| self.get(c, p)).sum()
    }

    /// Accuracy on class `c`'s queries (None when it has none).
    pub fn class_accuracy(&self, c: usize) -> Option<f64> {
        let s = self.support(c);
        (s > 0).then(|| f64::from(self.get(c, c)) / f64::from(s))
    }

    /// Mean of the per-class accuracies over classes with queries.
    pub fn balanced_accuracy(&self) -> f64 {
        let accs: Vec<f64> = (0..self.n).filter_map(|c| self.class_accuracy(c)).collect();
        if accs.is_empty() {
            0.0
        } else {
            accs.iter().sum::<f64>() / accs.len() as f64
        }
    }

    pub fn merge(&mut self, other: &Confusion) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }
}

/// Mean and sample standard deviation (0 for fewer than two values).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(class: u32) -> Match {
        Match {
            index: 0,
            class,
            score: 0.0,
        }
    }

    #[test]
    fn precision_counts_hits_over_n() {
        let r = [m(1), m(2), m(1), m(1), m(3)];
        assert_eq!(precision_at(&r, 1, 1), 1.0);
        assert_eq!(precision_at(&r, 1, 5), 0.6);
        // Only 5 retrieved: Eq. 8 still divides by 10.
        assert_eq!(precision_at(&r, 1, 10), 0.3);
    }

    #[test]
    fn confusion_accuracies() {
        let mut c = Confusion::new(3);
        for (t, p) in [(0, 0), (0, 1), (1, 1), (1, 1), (2, 0)] {
            c.add(t, p);
        }
        assert_eq!(c.accuracy(), 0.6);
        assert_eq!(c.class_accuracy(0), Some(0.5));
        assert_eq!(c.class_accuracy(2), Some(0.0));
        assert!((c.balanced_accuracy() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn mean_std_matches_hand_computation() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((s - 1.290_994_448_7).abs() < 1e-9);
        assert_eq!(mean_std(&[5.0]), (5.0, 0.0));
    }
}
